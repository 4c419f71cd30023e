"""Projected dynamics (m, c, g and their first two s-derivatives): time per grid."""

import platform

import numpy as np

import flextopp as ft
from flextopp.core.dynamics import project_dynamics
from common import median_seconds, write_section


def main() -> None:
    lines = ["# Path-projected dynamics", "",
             f"Machine: {platform.machine()}, Python {platform.python_version()}; median of 15 runs.",
             "", "| case | N | time [ms] |", "|---|---|---|"]
    for name in ("qb-2dof", "panda-sea"):
        c = ft.load_case(name)
        for N in (150, 1500):
            s = np.linspace(0, 1, N + 1)
            t = median_seconds(lambda: project_dynamics(c.robot, c.path, s), repeat=15)
            lines.append(f"| {name} | {N} | {t * 1e3:.2f} |")
    write_section("dynamics", lines)


if __name__ == "__main__":
    main()
