"""Global optimality: boxes, the convex relaxation's gap, and SCIP's branch-and-bound.

For each case: the local optimum (IPOPT), the time of the box tightening (one LP per bound,
HiGHS), the lower bound of the convex relaxation on those boxes (no branching) and its gap,
then SCIP from the local incumbent with a time limit: its final bound and gap, nodes, and the
first times at which the certified gap fell below 1 % and 0.1 % (if it did).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from flextopp.solvers.scip import solve_global_isolated as solve_global
from flextopp.solvers.lifted import lift
from flextopp.solvers.relaxation import linear_boxes, lower_bound
from flextopp.solvers.ipopt import solver_for
from common import first_nlp, write_section

TIME_LIMIT = float(sys.argv[1]) if len(sys.argv) > 1 and __name__ == "__main__" else 120.0


def first_time_below(trace: list, T: float, gap: float) -> str:
    for t, p, d in trace:
        if abs(p) < 1e19 and (min(p, T) - d) / min(p, T) <= gap:
            return f"{t:.1f} s"
    return "not reached"


def study(name: str, method: str, N: int) -> str:
    nlp = first_nlp(name, method, N)
    sol = solver_for(nlp.grid, nlp.u, nlp.canon).solve(nlp.canon, nlp.constant_guess())
    T = sol.objective
    prog = lift(nlp.grid, nlp.u, nlp.canon)
    t0 = time.perf_counter()
    boxes = linear_boxes(prog, T * (1 + 1e-6), prog.coefficients(sol.z))
    t_box = time.perf_counter() - t0
    t0 = time.perf_counter()
    lb = lower_bound(prog, boxes)[0]
    t_lb = time.perf_counter() - t0
    trace: list = []
    g = solve_global(prog, boxes, sol.z, time_limit=TIME_LIMIT, gap=1e-3, trace=trace)
    best = max(lb, g.lower_bound)
    Tg = min(T, g.objective)
    return (f"| {name} | {method.upper()} | {N} | {T:.6f} | {t_box:.1f} s | "
            f"{100 * (T - lb) / T:.1f} % ({t_lb:.1f} s) | {g.message} after {g.seconds:.0f} s, "
            f"{g.nodes} nodes | {100 * (Tg - best) / Tg:.2f} % | "
            f"{first_time_below(trace, T, 1e-2)} | {first_time_below(trace, T, 1e-3)} |")


def main() -> None:
    lines = ["# Global optimality (SCIP) and the convex relaxation", "",
             f"One run on this machine; SCIP's time limit {TIME_LIMIT:.0f} s; the first NLP "
             "of `plan()` (no refinement points). Gap = (T_local - bound) / T_local.", "",
             "| case | method | N | local T [s] | boxes (OBBT LPs) | relaxation gap (time) | "
             "SCIP | final certified gap | gap <= 1 % at | gap <= 0.1 % at |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    cases = [("qb-2dof", "ed", 8), ("qb-2dof", "ed", 12), ("qb-2dof", "ed", 20),
             ("qb-2dof", "ic", 12), ("qb-2dof-vertical", "ed", 12),
             ("qb-2dof", "ed", 150), ("panda-sea", "ed", 150)]
    for name, method, N in cases:
        lines.append(study(name, method, N))
        print(lines[-1], flush=True)
    write_section("global", lines)


if __name__ == "__main__":
    main()
