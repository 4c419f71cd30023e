"""A plan's certificate: the convex relaxation's lower bound on T and, with
``solver="global"``, SCIP's branch-and-bound in a child process, within the plan's time
limit."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from .options import PlanOptions
from .result import Certificate, Status
from .solvers.base import SolveOutcome
from .transcription.problem import Transcription

if TYPE_CHECKING:
    from .solvers.scip import GlobalSolution


__all__ = ["certify", "GLOBAL_STATUS", "AFTER_SCIP", "SCIP_START", "seconds_left",
           "no_time_for_scip"]


GLOBAL_STATUS = {
    SolveOutcome.OPTIMAL: Status.OPTIMAL, SolveOutcome.INFEASIBLE: Status.SOLVER_FAILURE,
    SolveOutcome.ITERATION_LIMIT: Status.ITERATION_LIMIT,
    SolveOutcome.TIME_LIMIT: Status.TIME_LIMIT, SolveOutcome.FAILURE: Status.SOLVER_FAILURE,
}


def certify(tr: Transcription, base: Transcription, z: np.ndarray, objective: float,
             opts: PlanOptions) -> tuple[Certificate, np.ndarray | None, Status, str]:
    """Lower bound on T (and, with solver="global", SCIP's branch-and-bound) for the
    problem whose local optimum is ``z``.  Returns the certificate, a better z if SCIP found
    one, the status of the plan and a message.

    Boxes: :func:`flextopp.solvers.relaxation.linear_boxes` with the cut-off T <= objective
    (1 + 1e-6).  Bound: the convex relaxation on those boxes
    (:func:`flextopp.solvers.relaxation.lower_bound`), and with solver="global" the larger of it and
    SCIP's dual bound.  The relaxation is built on ``base``, the transcription before
    verification-driven refinement: it has a subset of the constraint points of ``tr``, so
    its bound holds for ``tr`` too, and it leaves out the clusters of added points that
    make the LP badly conditioned and its boxes and LP 10-25x slower (qb-2dof ED, N = 8:
    0.5 s against 5.8 s)."""
    from .solvers.scip import solve_global_isolated
    from .solvers.lifted import lift
    from .solvers.relaxation import Boxes, linear_boxes, lower_bound

    t0 = time.perf_counter()
    cut = objective * (1 + 1e-6)
    prog0 = lift(base.grid, base.u, base.canon)
    boxes0 = linear_boxes(prog0, cut, prog0.coefficients(z))
    root = lower_bound(prog0, boxes0)[0]
    solved = bool(np.isfinite(root) and root <= cut)
    if not solved:
        # the relaxation holds the local optimum, so an LP declared infeasible (an infinite
        # "bound") or a value above the optimum is a numerical failure, not a proof: the
        # bound of the rows linear in the states alone, or the trivial bound 0
        alt = lower_bound(prog0, Boxes.unbounded(prog0.E))[0]
        root = float(alt) if np.isfinite(alt) and 0.0 <= alt <= cut else 0.0
    if opts.solver != "global":
        gap = (objective - root) / objective if np.isfinite(root) else 1.0
        cert = Certificate(solver="relaxation", lower_bound=float(root),
                           gap=float(max(0.0, gap)), root_bound=float(root), nodes=0,
                           seconds=time.perf_counter() - t0, status="relaxation solved"
                           if solved else "relaxation LP failed")
        return cert, None, Status.OPTIMAL, f"lower bound by convex relaxation " \
            f"{root:.6g} s"
    # SCIP branches on the same program as the relaxation, the one before refinement: its
    # bound holds for tr, an incumbent better than z is polished on tr below, and the
    # summary says which problem the live line's incumbent is of (the refined program's
    # boxes alone took 2.5 s of a 5 s limit on qb-2dof ED at N = 8).  SCIP stops in time
    # for what comes after it (a polish, the dense verification): the plan's time limit is
    # the whole plan's
    left = seconds_left(tr)
    g = (no_time_for_scip(left) if left < SCIP_START else
         solve_global_isolated(prog0, boxes0, z, time_limit=opts.time_limit, gap=opts.gap,
                               progress=opts.progress, deadline=time.time() + left))
    lb = max(root, g.lower_bound if abs(g.lower_bound) < 1e19 else -np.inf)
    # an incumbent of SCIP's less than 1e-6 below the local objective is the same point
    # to SCIP's feasibility tolerance; only a clearly better one replaces the local plan
    better = g.z is not None and g.objective < objective * (1 - 1e-6)
    ref = g.objective if better else objective
    cert = Certificate(solver="global", lower_bound=float(lb),
                       gap=float(max(0.0, (ref - lb) / ref)) if np.isfinite(lb) else 1.0,
                       root_bound=float(max(root, g.root_bound if abs(g.root_bound) < 1e19
                                            else -np.inf)),
                       nodes=g.nodes, seconds=time.perf_counter() - t0, status=g.message,
                       incumbent=float(g.objective) if g.z is not None else float("nan"),
                       before_refinement=tr.u.size != base.u.size)
    status = GLOBAL_STATUS[g.outcome]
    if g.outcome is SolveOutcome.INFEASIBLE:
        # the local optimum is feasible, so "infeasible" can only be numerical trouble
        msg = "SCIP reported the problem infeasible although the local plan is feasible"
    else:
        msg = f"{g.message}, gap {100 * cert.gap:.3g} %"
    return cert, g.z if better else None, status, msg


#: s of the plan's time limit kept for the work after SCIP (polish, verification, outputs)
AFTER_SCIP = 0.3
#: s SCIP's child process needs before it branches (a fresh interpreter importing NumPy,
#: SciPy, PySCIPOpt and the lifted program, then building the model: 1.9 s for the imports
#: alone here); with less of the time limit left SCIP is not started
SCIP_START = 2.5


def seconds_left(tr: Transcription) -> float:
    """Of the plan's time limit, what SCIP may use."""
    return tr.deadline - time.perf_counter() - AFTER_SCIP


def no_time_for_scip(left: float) -> "GlobalSolution":
    """SCIP's outcome when ``left`` s are too few to start its process."""
    from .solvers.scip import GlobalSolution
    left = max(0.0, left)
    return GlobalSolution(outcome=SolveOutcome.TIME_LIMIT, z=None, objective=float("nan"),
                          lower_bound=float("-inf"), gap=float("inf"),
                          root_bound=float("-inf"), nodes=0, seconds=0.0,
                          message=f"SCIP not started: {left:.1f} s of the time limit left, "
                                  f"less than its process needs to start (~{SCIP_START:g} s)")


