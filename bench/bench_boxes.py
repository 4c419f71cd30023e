"""Why the convex relaxation is weak: its gap on the valid boxes (OBBT) against its gap on
boxes that are *not* valid, drawn around the local optimum (a diagnosis, not a bound).

For qb-2dof ED the relaxation's gap is ~45 % at every N.  This script measures, on one
problem, (1) how wide the valid boxes are relative to the states of the local optimum, and
(2) which boxes the gap depends on: each state's valid box replaced by none, and all boxes
shrunk to hypothetical windows around the optimum."""

from __future__ import annotations

import sys
import time

import numpy as np

from common import first_nlp, write_section
from flextopp.solvers.lifted import lift
from flextopp.solvers.relaxation import Boxes, linear_boxes, lower_bound
from flextopp.solvers.ipopt import solver_for

STATES = ("b", "a1", "a2", "a3")


def main(name: str = "qb-2dof", method: str = "ed", N: int = 20) -> None:
    nlp = first_nlp(name, method, N)
    sol = solver_for(nlp.grid, nlp.u, nlp.canon).solve(nlp.canon, nlp.constant_guess())
    T = sol.objective
    prog = lift(nlp.grid, nlp.u, nlp.canon)
    c = prog.coefficients(sol.z)
    st = prog.states(c)
    bx = linear_boxes(prog, T * (1 + 1e-6), c)

    def gap(b: Boxes) -> str:
        lb = lower_bound(prog, b)[0]
        return f"{100 * (T - lb) / T:.1f} %" if np.isfinite(lb) else "LP failed"

    lines = ["# How the relaxation's gap depends on the boxes", "",
             f"{name} {method.upper()}, N = {N}, first NLP of `plan()`, local T = {T:.6f} s. "
             "Widths are relative to the local optimum's state at the same point: "
             "(hi - lo) / max(abs(x*), 1e-3 max abs(x*)); median and maximum over the "
             "evaluation points.", "",
             "## The valid boxes (OBBT over the rows linear in the states, T <= T_local)", "",
             "| state | median relative width | max relative width | points with lo at the floor |",
             "|---|---|---|---|"]
    for d, nm in enumerate(STATES):
        ref = np.maximum(np.abs(st[d]), 1e-3 * np.max(np.abs(st[d])))
        w = (bx.hi[d] - bx.lo[d]) / ref
        floor = f"{np.mean(bx.lo[0] <= 1.1e-8):.0%}" if d == 0 else ""
        lines.append(f"| {nm} | {np.median(w):.3g} | {np.max(w):.3g} | {floor} |")
    lines += ["", "## The gap on other boxes", "",
              "| boxes | valid | relaxation gap |", "|---|---|---|",
              f"| OBBT (what `--bound` uses) | yes | {gap(bx)} |"]
    for keep in ((0,), (0, 1), (0, 1, 2)):
        b = Boxes(bx.lo.copy(), bx.hi.copy())
        for d in range(1, 4):
            if d not in keep:
                b.lo[d], b.hi[d] = -np.inf, np.inf
        lines.append(f"| OBBT on {', '.join(STATES[d] for d in keep)} only, the other "
                     f"states free | yes | {gap(b)} |")
    for f in (2.0, 1.5, 1.25, 1.1):
        # b in [x*/f, f x*], each alpha in x* -+ (f - 1) |x*|, intersected with OBBT
        b = Boxes(bx.lo.copy(), bx.hi.copy())
        b.lo[0] = np.maximum(b.lo[0], st[0] / f)
        b.hi[0] = np.minimum(b.hi[0], st[0] * f)
        for d in range(1, 4):
            w = (f - 1.0) * np.abs(st[d]) + 1e-3
            b.lo[d] = np.maximum(b.lo[d], st[d] - w)
            b.hi[d] = np.minimum(b.hi[d], st[d] + w)
        lines.append(f"| b within x{f:g} of the optimum, a1..a3 within +-{100 * (f - 1):.0f} % "
                     f"| no | {gap(b)} |")
    lines += ["", "## Branching on b alone (a lead of #15), measured on oracle boxes", "",
              "b's box drawn around the optimum (not valid: what a branching on b's N + 4 "
              "spline coefficients would reach at a node containing the optimum), the "
              "boxes of a1..a3 either the valid OBBT ones or tightened again by OBBT given "
              "b's box (the rows linear in the states and the cut-off; what each node of "
              "such a branching would compute).", "",
              "| b's box | a1..a3 boxes | median width of a1, a2, a3 (relative) | "
              "relaxation gap | OBBT given b [s] |", "|---|---|---|---|---|"]
    for f in (2.0, 1.5, 1.25, 1.1, 1.05, 1.02):
        blo = np.maximum(bx.lo[0], st[0] / f)
        bhi = np.minimum(bx.hi[0], st[0] * f)
        b = Boxes(bx.lo.copy(), bx.hi.copy())
        b.lo[0], b.hi[0] = blo, bhi
        lines.append(f"| within x{f:g} | OBBT (valid) | - | {gap(b)} | - |")
        t0 = time.perf_counter()
        tb = linear_boxes(prog, T * (1 + 1e-6), c, b_box=(blo, bhi))
        secs = time.perf_counter() - t0
        tb.lo[0] = np.maximum(tb.lo[0], blo)
        tb.hi[0] = np.minimum(tb.hi[0], bhi)
        widths = []
        for d in range(1, 4):
            ref = np.maximum(np.abs(st[d]), 1e-3 * np.max(np.abs(st[d])))
            widths.append(f"{np.median((tb.hi[d] - tb.lo[d]) / ref):.3g}")
        lines.append(f"| within x{f:g} | OBBT given b's box | {', '.join(widths)} | "
                     f"{gap(tb)} | {secs:.1f} |")
    write_section("boxes", lines)


if __name__ == "__main__":
    main(*(sys.argv[1:3]), *(int(a) for a in sys.argv[3:4]))
