"""Planner timings (per solve once the NLP is built), growth with N, R vs toppra side by
side, and the convergence of T with N."""

import sys
import time
from pathlib import Path

import numpy as np

import flextopp as ft
from flextopp.solvers.ipopt import solver_for
from common import first_nlp, median_seconds, write_section

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from oracles import toppra_r  # noqa: E402


def solve_only(name: str, method: str, N: int, repeat: int = 5) -> tuple[float, int, float]:
    """Median IPOPT time of one solve of the first NLP of plan() (built and cached)."""
    nlp = first_nlp(name, method, N)
    grid, u, canon, z = nlp.grid, nlp.u, nlp.canon, nlp.constant_guess()
    t0 = time.perf_counter()
    solver = solver_for(grid, u, canon)
    build = time.perf_counter() - t0
    sols = [solver.solve(canon, z) for _ in range(repeat)]
    return float(np.median([s.seconds for s in sols])), sols[0].iterations, build


def main() -> None:
    lines = ["# Planner benchmarks", "",
             "All figures measured in one run of `make bench` on this 2-core machine; times "
             "are medians.", "",
             "## One IPOPT solve (NLP built once, constant-speed initial guess)", "",
             "| case | method | N | solve [s] | IPOPT iterations | build [s] |",
             "|---|---|---|---|---|---|"]
    for name, m, N in (("qb-2dof", "ed", 150), ("qb-2dof", "ic", 150), ("qb-2dof", "r", 150),
                       ("qb-2dof-vertical", "ed", 150), ("panda-sea", "ed", 150),
                       ("qb-2dof", "ed", 300), ("qb-2dof", "ed", 600),
                       ("qb-2dof", "ed", 1500)):
        t, it, b = solve_only(name, m, N, repeat=3 if N > 300 else 5)
        lines.append(f"| {name} | {m.upper()} | {N} | {t:.3f} | {it} | {b:.2f} |")
    lines += ["", "## Whole `plan()` call (projection, guess, solve, refinement, verification)",
              "", "| case | method | T [s] | status | wall [s] |", "|---|---|---|---|---|"]
    for name, m in (("qb-2dof", "r"), ("qb-2dof", "ic"), ("qb-2dof", "ed"),
                    ("qb-2dof-vertical", "ed"), ("panda-sea", "ed")):
        c = ft.load_case(name)
        ft.plan(c.robot, c.path, c.bounds, m)     # builds and caches the NLPs
        t0 = time.perf_counter()
        p = ft.plan(c.robot, c.path, c.bounds, m)
        lines.append(f"| {name} | {m.upper()} | {p.duration:.6f} | {p.status.value} | "
                     f"{time.perf_counter() - t0:.3f} |")
    lines += ["", "## Method R: flextopp vs toppra at equal N (same machine, same run)", "",
              "| case | N | flextopp T [s] | toppra T [s] | flextopp solve [s] | toppra [s] | ratio |",
              "|---|---|---|---|---|---|---|"]
    for name in ("qb-2dof-vertical", "panda-sea"):
        c = ft.load_case(name)
        for N in (150, 1500):
            t_f, _, _ = solve_only(name, "r", N, repeat=3)
            p = ft.plan(c.robot, c.path, c.bounds, "r", options=ft.PlanOptions(grid=N))
            t_t = median_seconds(lambda: toppra_r(c.robot, c.path, c.bounds, N), repeat=5)
            T_t = toppra_r(c.robot, c.path, c.bounds, N)
            lines.append(f"| {name} | {N} | {p.duration:.6f} | {T_t:.6f} | {t_f:.3f} | "
                         f"{t_t:.3f} | {t_f / t_t:.1f} |")
    lines += ["", "## Convergence of T with N (ED)", "",
              "| case | N | T [s] | (T - T_finest) / T_finest |", "|---|---|---|---|"]
    for name in ("qb-2dof", "qb-2dof-vertical", "panda-sea"):
        c = ft.load_case(name)
        Ns = (50, 100, 150, 300, 600, 1200) if name != "panda-sea" else (50, 100, 150, 300, 600)
        Ts = {N: ft.plan(c.robot, c.path, c.bounds, "ed",
                         options=ft.PlanOptions(grid=N)).duration for N in Ns}
        ref = Ts[Ns[-1]]
        for N in Ns:
            lines.append(f"| {name} | {N} | {Ts[N]:.6f} | {(Ts[N] - ref) / ref:+.2e} |")
    write_section("planners", lines)


if __name__ == "__main__":
    main()
