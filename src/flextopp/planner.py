"""The planning pipeline end to end: robot + path + bounds + method -> :class:`Plan`.

Strategy of the local solve (documented in docs/method.md):

1. the path is re-timed by :class:`EndClusteredPath` with contact order p = the highest time
   derivative the method bounds (2 for R, 4 for IC and ED), so b(u) is smooth and positive;
2. rest-to-rest feasibility is checked before solving: at both ends the robot is at rest, so
   every acceleration-level quantity equals its static value (motor angle q + K^-1 g, motor
   torque g ...) and must lie within its bound; a violation is an ``INFEASIBLE`` status
   naming the bound, joint and s (:mod:`flextopp.diagnosis`);
3. the initial guess is feasible: the constant b(u) = kappa (a smooth rest-to-rest motion
   with u' constant), with kappa the largest value for which every bound holds;
4. the banded interior-point solver (:mod:`flextopp.solvers.banded`; IPOPT when it gives
   up, or with ``solver="ipopt"``) solves the NLP with constraints at the nodes, the
   interval midpoints and (because the coefficients of the higher derivatives of b vanish
   at the ends of the re-timed path) on a finer sampling of the first and last intervals;
5. the plan is verified on a dense resampling; points where a bound is exceeded by more than
   ``REFINE_SHARE`` of ``options.dense_tolerance`` are added to the constraint sampling
   and the NLP is re-solved from the previous solution (at most ``refinements`` times);
6. with ``bound`` or ``solver="global"`` the plan gets its certificate
   (:mod:`flextopp.certify`).
"""


from __future__ import annotations

import time
from functools import partial
from dataclasses import dataclass, replace
from typing import Any, Callable, Iterable

import numpy as np

from .core.constraints import Bounds, Method
from .core.path_constraints import Constraint as PathConstraint
from .core.quantities import Quantity, needs_dynamics
from .errors import FlexToppError, InvalidInputError
from .progress import logger
from .model.robot import Robot
from .options import PlanOptions
from .path import Path
from .result import Infeasibility, Plan, Status
from .solvers import local_solver
from .solvers.base import Effort, LocalSolution, SolveOutcome
from .path.states import PathState, RemainderRetiming, RobotState, SubPath
from .transcription.boundary import Ends, resolve_boundary
from .transcription.problem import (Transcription, path_constraints,
                                    remainder_problem,
                                    scaled_constraints,
                                    transcribe)
from .transcription.quartic import Grid, PiecewiseQuartic
from .verify import DenseSampling, Resampling, dense_sampling, resample_dense
from .certify import certify
from .diagnosis import screened, static_check, user_key, worst_violation

__all__ = ["PlanOptions", "plan", "transcribe", "Transcription"]


_OUTCOME_STATUS = {
    SolveOutcome.OPTIMAL: Status.OPTIMAL, SolveOutcome.INFEASIBLE: Status.INFEASIBLE,
    SolveOutcome.ITERATION_LIMIT: Status.ITERATION_LIMIT,
    SolveOutcome.TIME_LIMIT: Status.TIME_LIMIT, SolveOutcome.FAILURE: Status.SOLVER_FAILURE,
}


#: the refinement re-solves while a dense peak exceeds 1 + REFINE_SHARE * dense_tolerance:
#: the added points then hold the bound to well inside the contract at the next peaks
REFINE_SHARE = 0.5


#: how far (in intervals of the grid) beside a peak that exceeds the refinement's level an
#: overshoot of a bound is added to the constraint sampling with it, and from what level
#: on (1 + ARC_SHARE * dense_tolerance: 1e-4 by default, far above the solvers' own
#: round-off, so that two solvers of one NLP refine it alike)
ARC_INTERVALS = 3
ARC_SHARE = 0.1


def _beside(grid: Grid, u: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """The points of ``u`` within ARC_INTERVALS intervals of ``grid`` of a point where
    ``bad``."""
    j, _ = grid.locate(u)
    hit = np.zeros(grid.N + 2 * ARC_INTERVALS + 1, dtype=bool)
    hit[j[bad] + ARC_INTERVALS] = True
    near = np.convolve(hit, np.ones(2 * ARC_INTERVALS + 1), mode="same") > 0
    return near[j + ARC_INTERVALS]


@dataclass
class _Solved:
    """The outcome of the local solve with verification-driven refinement."""

    tr: Transcription                      #: the transcription the last solve ran on
    base: Transcription                    #: the transcription before refinement
    sol: LocalSolution                     #: the last solve
    status: Status
    effort: Effort                         #: of every solve, the refinements' too
    dense: Resampling | None
    #: the dense sampling of the grid the solves ran on (what a seed keeps of it)
    sampled: DenseSampling | None = None


class Seed:
    """What a re-plan from a state of a plan starts from (:attr:`Plan.seed`): the
    transcription the plan's final solve ran on (its refinement's points included), that
    solve's time scale, the banded solver's final iterate, and the dense sampling of its
    grid (a re-plan's verification takes over its dynamics after the first intervals)."""

    __slots__ = ("tr", "warm", "scale", "dense")

    def __init__(self, tr: Transcription, warm: Any, scale: float,
                 dense: DenseSampling | None = None) -> None:
        self.tr, self.warm, self.scale, self.dense = tr, warm, scale, dense


def _solve_refined(tr: Transcription, constrained: tuple[Quantity, ...],
                   z0: np.ndarray | None = None, warm0: object | None = None,
                   fallback: bool = True,
                   dense_from: tuple[DenseSampling, float] | None = None) -> _Solved:
    """Solve from the constant start (or ``z0``: a re-plan on the remainder of the plan its
    start state was sampled from starts from that plan's motion); while the dense
    resampling of the solution exceeds a bound by more than REFINE_SHARE of the dense
    tolerance, add those points to the constraint sampling and re-solve from the previous
    solution (at most ``options.refinements`` times); the
    banded solver's re-solve starts warm, from its own final iterate (multipliers and slacks
    of the rows it shares with the previous NLP, docs/method.md §9); ``warm0``: the first
    solve's warm start (a re-plan's, :class:`MappedWarm`); ``fallback``: IPOPT after a
    banded solver that gave up (see :func:`_local_solve`); ``dense_from``: the dense
    sampling of the plan this is the remainder of, and x_t (its dynamics taken over,
    :func:`flextopp.verify.dense_sampling`)."""
    opts, grid = tr.options, tr.grid
    base = tr
    scale = tr.time_scale()
    z = tr.constant_guess() if z0 is None else z0
    effort = Effort()
    extra_u: np.ndarray | None = None
    dense = None
    warm: object | None = warm0
    sampled: DenseSampling | None = None     # what the dense checks of this grid share
    for it in range(opts.refinements + 1):
        sol = _local_solve(tr, z, scale, warm, fallback=fallback)
        effort += sol.effort
        status = _OUTCOME_STATUS[sol.outcome]
        if status is not Status.OPTIMAL:
            break
        z = sol.z
        warm = sol.warm
        if sampled is None:
            sampled = dense_sampling(grid, tr.robot, tr.path, tr.bounds, constrained,
                                     tr.path_constraints,
                                     reuse=dense_from)
        dense = resample_dense(PiecewiseQuartic(grid, z), tr.robot, tr.path, tr.bounds,
                               constrained, sampled, tr.path_constraints)
        ud, worst = dense.u, dense.worst
        bad = (worst > 1.0 + REFINE_SHARE * opts.dense_tolerance) & dense.steers
        # a point that fails the contract itself is added wherever it was located
        bad |= worst > 1.0 + opts.dense_tolerance
        if not bad.any() or it == opts.refinements:
            break      # (tr stays the transcription this solution was computed on)
        # an overshoot beside a bad peak is the same active arc: pinned alone, the worst
        # peaks move to the arc's other intervals (a round of refinement each)
        bad |= (_beside(grid, ud, bad) & dense.steers
                & (worst > 1.0 + ARC_SHARE * opts.dense_tolerance))
        extra_u = ud[bad] if extra_u is None else np.concatenate([extra_u, ud[bad]])
        tr = tr.resample(extra_u)
    if it > 0 and status is Status.INFEASIBLE:
        # the first NLP was solved: only the points the dense check added make it infeasible
        sol = replace(sol, message=f"{sol.message}; after {it} refinement(s) of the constraint "
                      "sampling on this grid, whose first solution exceeded a bound between "
                      "its points: a finer grid may be feasible")
    return _Solved(tr, base, sol, status, effort, dense, sampled)


def _local_solve(tr: Transcription, z0: np.ndarray, scale: float,
                 warm: object | None = None, tol: float | None = None,
                 fallback: bool = True) -> LocalSolution:
    """One local solve of ``tr`` from ``z0``, in the scaled state b~ = b / scale (b of order
    one whatever the units of the bounds: a monomial of degree d scales by scale^d, a
    velocity-level row by sqrt(scale) more), returned in the original units.  ``warm``:
    ``LocalSolution.warm`` of an earlier banded solve in the same scaled units (the banded
    solver uses it where its rows match, see BandedSolver.solve; IPOPT ignores it).
    ``tol``: the solver's KKT tolerance instead of its default (1e-9); ``fallback``: IPOPT
    from the same start when the banded solver gives up (not for a re-plan's warm attempt,
    which has the usual way to fall back on)."""
    opts = tr.options

    def run(k: float, name: str) -> LocalSolution:
        left = tr.deadline - time.perf_counter()
        if left <= 0:
            return LocalSolution(SolveOutcome.TIME_LIMIT, z0, float("nan"), 0, 0.0,
                                 f"time limit of {opts.time_limit:g} s reached before the "
                                 f"{_SOLVER_NAMES[name]} ran", solver=name)
        # the time left, rounded down to a power of two seconds (a solver is built per set
        # of options: this keeps their number small), at most the plan's time limit
        budget = 2.0 ** np.floor(np.log2(left)) if left >= 1.0 else left
        wall = {"max_wall_time": float(min(opts.time_limit, budget))}
        canon = scaled_constraints(tr.canon, k)
        options = {**wall, **dict(opts.ipopt)} if name == "ipopt" else dict(wall)
        if tol is not None:
            options["tol"] = tol
        solver = local_solver(name, tr.grid, tr.u, canon, options)
        # a warm start belongs to the scaled units it was computed in
        sol = solver.solve(canon, z0 / k, warm=warm if k == scale else None)
        return replace(sol, z=sol.z * k, objective=sol.objective / np.sqrt(k), solver=name)

    def solve(k: float) -> LocalSolution:
        if opts.solver != "banded":
            return run(k, "ipopt")
        sol = run(k, "banded")
        if sol.outcome not in _FALLBACK or time.perf_counter() >= tr.deadline \
                or not fallback:
            return sol
        # the banded solver gave up (not: proved infeasibility): IPOPT from the same start
        alt = run(k, "ipopt")
        return replace(alt.with_effort(alt.effort + sol.effort),
                       message=f"{alt.message} (IPOPT after the banded solver's "
                       f"{sol.outcome.value}: {sol.message})")

    sol = solve(scale)
    if (sol.outcome in _RETRY_UNSCALED and scale != 1.0 and sol.solver == "ipopt"
            and time.perf_counter() < tr.deadline):
        # bounds of very different time scales (a velocity bound 1e-3 with an acceleration
        # bound 50, say) leave b spanning many orders of magnitude over the path; scaling
        # by kappa then sometimes fails where the unscaled problem does not (and the other
        # way round): retry in the original units and keep the better outcome
        alt = solve(1.0)
        alt = alt.with_effort(alt.effort + sol.effort)
        if alt.outcome is SolveOutcome.OPTIMAL or sol.outcome is not SolveOutcome.OPTIMAL:
            sol = alt
    return sol


#: outcomes of the scaled solve after which the unscaled one is tried
_RETRY_UNSCALED = (SolveOutcome.FAILURE, SolveOutcome.ITERATION_LIMIT,
                   SolveOutcome.INFEASIBLE)

#: outcomes of the banded solver after which IPOPT solves the same problem (INFEASIBLE is a
#: phase-1 verdict and TIME_LIMIT leaves no time: neither falls back)
_FALLBACK = (SolveOutcome.FAILURE, SolveOutcome.ITERATION_LIMIT)

#: how a plan's message names the local solver
_SOLVER_NAMES = {"banded": "banded solver", "ipopt": "IPOPT"}


def _finish(tr: Transcription, status: Status, b: PiecewiseQuartic | None, effort: Effort,
            msg: str, inf: Infeasibility | None = None,
            obj: float = float("nan"),
            resampled: Resampling | None = None,
            solver: str = "none", seed: Seed | None = None) -> Plan:
    """The plan, densely verified when it has a trajectory: every status that returns a
    trajectory says when it exceeds a bound (OPTIMAL becomes BOUND_EXCEEDED).  ``solver``:
    the local solver that produced ``b``."""
    if inf is not None and inf.quantity in {q.value for q in Quantity}:
        inf = replace(inf, quantity=user_key(tr, Quantity(inf.quantity)))
    if inf is not None and tr.span != (0.0, 1.0):
        # found in s of the part planned; reported in s of the path given
        s0, L = tr.span[0], tr.span[1] - tr.span[0]

        def given(x: float | None) -> float | None:
            return None if x is None else s0 + L * x

        inf = replace(inf, s=s0 + L * inf.s, s_end=given(inf.s_end),
                      s_worst=given(inf.s_worst))
    p = Plan(method=tr.method, status=status, start=tr.start, end=tr.end, span=tr.span,
             duration=float("nan") if b is None else b.duration, robot=tr.robot,
             path=tr.path, bounds=tr.bounds,
             constrained=tr.quantities, constraints=tr.path_constraints, b=b,
             solve_seconds=effort.seconds, iterations=effort.iterations, message=msg,
             infeasibility=inf, objective=obj, solver=solver,
             dense_tolerance=tr.options.dense_tolerance, options=tr.options, seed=seed)
    if b is None:
        return p
    ver = p.verify(resampled)
    if not ver.ok:
        q, r = ver.worst_constrained
        status = Status.BOUND_EXCEEDED if status is Status.OPTIMAL else status
        msg = f"{msg}; dense peak of {q} is {r:.5f} > 1 + {ver.tolerance:g}"
    return replace(p, status=status, message=msg, verification=ver)


def _certified(solved: _Solved, opts: PlanOptions) -> Plan:
    """The optimal local plan with its certificate (lower bound, or SCIP's branch-and-bound,
    whose better incumbent is polished by the local solver and kept if better)."""
    tr, sol = solved.tr, solved.sol
    effort, dense = solved.effort, solved.dense
    bq = PiecewiseQuartic(tr.grid, sol.z)
    cert, z_glob, gstatus, gmsg = certify(tr, solved.base, sol.z, sol.objective, opts)
    obj, msg = sol.objective, f"{sol.message}; {gmsg}"
    solver = sol.solver
    if z_glob is not None:
        pol = _local_solve(tr, z_glob, tr.time_scale())
        effort += pol.effort
        if pol.outcome is SolveOutcome.OPTIMAL and pol.objective < sol.objective:
            bq = PiecewiseQuartic(tr.grid, pol.z)
            obj = pol.objective
            msg += "; incumbent improved by branch-and-bound"
            dense = None
            solver = pol.solver
    p = _finish(tr, gstatus, bq, effort, msg, obj=obj,
                resampled=dense, solver=solver)
    if np.isfinite(obj) and obj > 0:
        cert = replace(cert, gap=max(0.0, (obj - cert.lower_bound) / obj))
    return replace(p, certificate=cert)


def plan(robot: Robot, path: Path, bounds: Bounds, method: Method | str = Method.ED, *,
         extra: Iterable[Quantity | str] = (), options: PlanOptions | None = None,
         start: PathState | RobotState | None = None,
         end: PathState | None = None,
         constraints: Iterable[PathConstraint] = ()) -> Plan:
    """Time-optimal motion of ``robot`` along ``path`` within ``bounds``, from rest to rest
    (the first p - 1 time derivatives of s vanish at both ends, p the highest derivative
    order the bounds involve: 4 for IC and ED, 2 for R; see
    :data:`flextopp.transcription.TIME_DERIVATIVE_ORDER`) unless ``start``/``end`` say
    otherwise.

    ``start``, ``end``: boundary states (:class:`flextopp.PathState`: s_dot, s_ddot, s_dddot
    in the coordinate of ``path``; rest by default).  An end in motion fixes the time
    derivatives of s below p (s_dot always, s_ddot from p = 3, s_dddot from p = 4).  A start
    with ``s`` > 0 (e.g. :meth:`flextopp.Plan.state_at`) plans the remaining path from s
    to 1.  ``path`` a :class:`flextopp.SubPath` and ``start.s`` its ``s0`` (to 1e-12): the
    state is read as one of the parent path (``state = plan.state_at(t)``, then
    ``plan(robot, SubPath(path, state.s), bounds, m, start=state)`` plans the same as
    ``plan(robot, path, bounds, m, start=state)`` for bounds constant in s; ``end``, bounds
    tabulated in s and the outputs are of the path given, the sub-path).  Where the fresh
    transcription of a re-plan does not hold the bounds, a state sampled from a plan is
    re-planned on that plan's remainder (its re-timing and nodes, on which its own
    continuation is feasible; docs/method.md §11).  ``start`` may also be a measured
    :class:`flextopp.RobotState` (q, q_dot, theta,
    theta_dot), converted to the path state it implies (a typed error if it is off the path
    or not consistent with the model).  A boundary state outside a bound, or from which no
    motion meets the bounds, is an ``INFEASIBLE`` plan that names the bound.

    ``method`` selects the constrained quantities (R, IC, ED or exactly the bounds given,
    docs/method.md); ``extra`` adds more (e.g. ``["link_jerk"]`` with ED).  ``constraints``
    adds bounds no built-in quantity is: :class:`flextopp.Constraint` (a user's first- or
    second-order constraint, a Cartesian speed, angular speed or acceleration of a frame),
    planned, verified densely and named in an infeasibility by its name.  Invalid input
    raises a typed error before any solving; an infeasible problem returns a plan with
    ``status == INFEASIBLE`` and ``infeasibility`` naming the bound, joint and path
    coordinate.  ``plan.duration_error`` estimates the discretisation error of T from a
    second solve on half the grid (|T_N - T_N/2|, see :func:`_with_error`); with
    ``options.grid == "auto"`` the grid is doubled from AUTO_START until that estimate is
    below ``options.tolerance`` relative.

    Pipeline: transcribe -> checks -> solve with refinement -> (certify) -> verify
    (-> second grid for the accuracy estimate).
    """
    opts = (options or PlanOptions()).validated()
    if (opts.solver == "global" or opts.bound) and isinstance(robot, Robot) \
            and not robot.linear_springs:
        # (before any solving: the lifted program of the lower bound and SCIP is linear in
        # the monomials; a local solve that ends at its time limit would never reach it)
        raise InvalidInputError("plan.solver", "the global solver takes linear springs "
                                "only; use the local solver (banded or ipopt) for "
                                "nonlinear ones", value=opts.solver)
    if opts.preset == "planned":
        from .preset import plan_planned_preset     # (it plans through this function)
        return plan_planned_preset(robot, path, bounds, method, extra=extra, options=opts,
                                   start=start, end=end, constraints=constraints)
    if opts.ipopt:
        from .solvers.ipopt import check_options
        check_options(dict(opts.ipopt))
        if opts.solver == "banded":
            logger.warning(IPOPT_UNUSED)
    if isinstance(robot, Robot) and robot.scheduled:
        for name, st in (("start", start), ("end", end)):
            if st is not None and not (isinstance(st, PathState) and st.is_rest
                                       and st.s in (None, 0.0, 1.0)):
                raise InvalidInputError(name, "a robot whose preset changes along the path "
                                        "is planned from rest to rest (a state in motion "
                                        "or a re-plan from s > 0: not yet)",
                                        value=type(st).__name__)
    # a start with s > 0 plans the rest of the path: the sub-path from s, its part of path
    path, ends, span = resolve_boundary(robot, path, start, end)
    if span != (0.0, 1.0):
        # bounds tabulated in s are of the path given: read them on the part planned
        bounds = bounds.validated(robot).restricted(*span)
    t0 = time.perf_counter()
    cons = tuple(path_constraints(constraints, robot))
    if span != (0.0, 1.0):          # (as the bounds: a table in s is of the path given)
        cons = tuple(c.with_bound(c.bound.restricted(*span)) for c in cons)
    fresh: Transcription | None = None
    if opts.grid == "auto":
        p = _plan_auto(robot, path, bounds, method, extra, opts, ends, span, cons)
    else:
        p, fresh = _plan_grid_tr(robot, path, bounds, method, extra, opts, ends, span, cons)
    coarse: Callable[..., tuple[float | None, Effort]] | None = None
    if isinstance(p.path, RemainderRetiming):
        # planned on the remainder of the plan its start was sampled from (on that plan's
        # grid, whatever N): the estimate is from every second of those nodes
        p = replace(p, duration_error=None)
        if opts.accuracy or opts.grid == "auto":
            coarse = _coarse_remainder
    elif opts.grid != "auto" and opts.accuracy:
        coarse = partial(_coarse_duration, fine=fresh)
    if opts.ipopt and p.solver == "banded":
        p = replace(p, message=f"{p.message}; {IPOPT_UNUSED} (unused here)")
    if coarse is not None and p.status is Status.OPTIMAL:
        try:
            p = _with_error(p, *coarse(robot, path, bounds, method, extra, opts,
                                       t0 + opts.time_limit, ends, cons))
        except FlexToppError as exc:
            # the estimate is an addition to the plan: its failure leaves the plan as it is
            p = replace(p, duration_error_note=f"the second grid could not be planned "
                        f"({type(exc).__name__}: {exc})")
    return p


#: what is said (a warning, and the message of a plan the banded solver returned) when IPOPT
#: options are given with the banded solver
IPOPT_UNUSED = ("plan.ipopt options apply to IPOPT alone: with solver 'banded' (the "
                "default) IPOPT runs only as its fallback; solver 'ipopt' uses them throughout")


#: first grid of grid="auto", and the largest it goes to
AUTO_START, AUTO_MAX = 50, 3200


def _with_error(p: Plan, coarse: float | None, effort: Effort = Effort()) -> Plan:
    """``p`` with the estimate |T_N - T_N/2| of its error, given the coarse grid's T (None:
    not optimal there, no estimate).  At second order the error is a third of that
    difference (the reference cases), but on harder paths, where active sets change between
    grids, convergence is slower: on the randomized benchmark the true error reached twice
    |T_N - T_N/2| / 3, so the undivided difference is the estimate (docs/bench/robustness.md)."""
    total = Effort(p.solve_seconds, p.iterations) + effort
    p = replace(p, solve_seconds=total.seconds, iterations=total.iterations)
    if coarse is None:
        return replace(p, duration_error_note="the second grid's solve was not optimal")
    return replace(p, duration_error=abs(p.duration - coarse))


#: the KKT tolerance of the second grid's solve, whose T only enters |T_N - T_N/2|: the
#: barrier's bias in T is of the order of the tolerance.  Measured on the reference cases
#: against the solvers' 1e-9: 4-5 of ~27 iterations fewer, the estimate within 0.5 % of
#: itself (1e-6 doubled R's estimate of 3.5e-5)
COARSE_TOL = 1e-7


def _coarse_duration(robot: Robot, path: Path, bounds: Bounds, method: Method | str,
                     extra: Iterable[Quantity | str], opts: PlanOptions, deadline: float,
                     ends: Ends = (None, None), cons: tuple[PathConstraint, ...] = (), *,
                     fine: Transcription | None = None) -> tuple[float | None, Effort]:
    """T on half the grid (one local solve, no refinement or verification: only T is
    needed), the effort it took.  ``fine``: the plan's fresh transcription, whose re-timing
    and dynamics the coarse grid reuses (:meth:`Transcription.coarsened`)."""
    o = replace(opts, grid=max(8, opts.intervals // 2), bound=False,
                solver="local" if opts.solver == "global" else opts.solver)
    if fine is not None:
        tr = replace(fine.coarsened(o), deadline=deadline)
    else:
        tr = replace(transcribe(robot, path, bounds, method, extra=extra, options=o,
                                start=ends[0], end=ends[1], constraints=cons, check=False),
                     deadline=deadline)
    sol = _local_solve(tr, tr.constant_guess(), tr.time_scale(), tol=COARSE_TOL)
    if sol.outcome is not SolveOutcome.OPTIMAL:
        return None, sol.effort
    return PiecewiseQuartic(tr.grid, sol.z).duration, sol.effort


def _coarse_remainder(robot: Robot, path: Path, bounds: Bounds, method: Method | str,
                      extra: Iterable[Quantity | str], opts: PlanOptions, deadline: float,
                      ends: Ends, cons: tuple[PathConstraint, ...] = ()
                      ) -> tuple[float | None, Effort]:
    """T of a re-plan on the remainder of its start's plan with every second node of that
    remainder (one local solve from the start's motion), the effort it took."""
    # (the grid of this transcription is not used: the remainder has the old plan's nodes)
    o = replace(opts, grid=AUTO_START, bound=False,
                solver="local" if opts.solver == "global" else opts.solver)
    tr = replace(transcribe(robot, path, bounds, method, extra=extra, options=o,
                            start=ends[0], end=ends[1], constraints=cons, check=False),
                 deadline=deadline)
    rem = remainder_problem(tr, stride=2)
    if rem is None:
        return None, Effort()
    ctr = rem[0]
    sol = _local_solve(ctr, ctr.constant_guess(), ctr.time_scale(), tol=COARSE_TOL)
    if sol.outcome is not SolveOutcome.OPTIMAL:
        return None, sol.effort
    return PiecewiseQuartic(ctr.grid, sol.z).duration, sol.effort


def _plan_auto(robot: Robot, path: Path, bounds: Bounds, method: Method | str,
               extra: Iterable[Quantity | str], opts: PlanOptions,
               ends: Ends = (None, None), span: tuple[float, float] = (0.0, 1.0),
               cons: tuple[PathConstraint, ...] = ()) -> Plan:
    """Double the grid from AUTO_START until the error estimate is below the tolerance."""
    extra = tuple(extra)
    N = AUTO_START
    prev = _plan_grid(robot, path, bounds, method, extra, replace(opts, grid=N), ends, span,
                      cons)
    logger.info("grid=auto: N = %d, %s, T = %.6g s", N, prev.status.value, prev.duration)
    while True:
        if prev.status is not Status.OPTIMAL:
            return prev
        N *= 2
        cur = _plan_grid(robot, path, bounds, method, extra, replace(opts, grid=N), ends,
                         span, cons)
        cur = _with_error(cur, prev.duration)
        done = (cur.duration_error is not None
                and cur.duration_error <= opts.tolerance * cur.duration)
        logger.info("grid=auto: N = %d, %s, T = %.6g s, |T_N - T_N/2| = %s (tolerance "
                    "%.3g %%)", N, cur.status.value, cur.duration,
                    "-" if cur.duration_error is None
                    else f"{100 * cur.duration_error / cur.duration:.3g} %",
                    100 * opts.tolerance)
        if cur.status is not Status.OPTIMAL or done or N >= AUTO_MAX:
            return cur
        prev = cur


#: the widening of the bounds (times their half-width) with which a boundary state in
#: motion that is infeasible under the exact bounds is re-planned (see _plan_grid)
NO_SLACK = 2e-3


#: what a plan's message says of a re-plan solved on its origin's remainder, or widened
_ON_REMAINDER = ("; planned on the grid and re-timing of the remainder of the plan the start "
                 "state was sampled from")
_NO_SLACK_NOTE = ("; the boundary state leaves no slack under the bounds (its only "
                  "continuation is a time-optimal braking or approach to a bound): planned "
                  "with the bounds widened by {:g} of their half-width")


def _solve_boundary(tr: Transcription, constrained: tuple[Quantity, ...],
                    spent: Effort = Effort()) -> tuple[_Solved, str]:
    """The local solve with refinement, and a note for the plan's message.

    The fresh transcription first (the grid and accuracy the options ask for).  If its plan
    does not hold the bounds (infeasible, a limit, or a dense peak above them) with a
    boundary state in motion, a start sampled from a plan (``start.origin`` a
    SampledMotion) is re-planned on that plan's remainder: its re-timing and its nodes after
    the state, on which the plan's own continuation is a feasible start
    (:func:`remainder_problem`).  On a time-optimal approach to a bound (a braking phase, a
    derivative braked at its bound) that continuation is the only one, which a fresh
    transcription meets only to its discretisation error.  Then both with the bounds
    widened by NO_SLACK (every plan is verified against the bounds themselves,
    docs/method.md §11)."""
    moving = not (tr.start.is_rest and tr.end.is_rest)
    solved = _solve_refined(tr, constrained)
    solved = replace(solved, effort=solved.effort + spent)   # (a seeded attempt's too)
    effort = solved.effort
    held = solved.status is Status.OPTIMAL and (
        solved.dense is None
        or float(solved.dense.worst.max()) <= 1.0 + tr.options.dense_tolerance)
    if held or not moving or time.perf_counter() >= tr.deadline:
        return solved, ""
    remainder = remainder_problem(tr)
    note = ""
    # each attempt's transcription built only when it is tried
    attempts: list[tuple[Callable[[], Transcription], np.ndarray | None, str]] = []
    widened = _NO_SLACK_NOTE.format(NO_SLACK)
    if remainder is not None:
        rem_tr = remainder[0]
        attempts.append((lambda: rem_tr, remainder[1], _ON_REMAINDER))
    attempts.append((lambda: tr.relaxed(NO_SLACK), None, widened))
    if remainder is not None:
        attempts.append((lambda: rem_tr.relaxed(NO_SLACK), remainder[1],
                         _ON_REMAINDER + widened))
    for make, z0, why in attempts:
        if time.perf_counter() >= tr.deadline:
            break
        retry = _solve_refined(make(), constrained, z0)
        effort += retry.effort
        if retry.status is Status.OPTIMAL:
            solved, note = retry, why
            break
    # (not solved: the fresh transcription's verdict, against the exact bounds, is reported)
    return replace(solved, effort=effort), note


def _from_seed(tr: Transcription, constrained: tuple[Quantity, ...]
               ) -> tuple[_Solved | None, Effort]:
    """A re-plan from a state sampled from a plan that has a :class:`Seed` (banded solver,
    linear springs): the remainder of that plan on its own points and dynamics, the banded
    solve warm from its final iterate (:class:`MappedWarm`, docs/method.md §12); the solve
    when it is optimal and holds the bounds densely, else None (the re-plan then goes the
    usual way: a fresh transcription, then the remainder); and the effort it took."""
    motion = tr.start.origin
    seed = getattr(motion, "seed", None)
    if not isinstance(seed, Seed) or tr.options.solver != "banded" or tr.options.bound \
            or not tr.robot.linear_springs or tr.robot.scheduled or not tr.end.is_rest \
            or not seed.tr.end.is_rest or seed.tr.robot is not tr.robot \
            or seed.tr.path is not getattr(motion, "path", None) \
            or not np.array_equal(seed.tr.grid.u, getattr(motion, "b").grid.u) \
            or not _same_given_path(seed.tr, tr):
        # (a lower bound, a plan that ended in motion, another robot, path or motion:
        # the usual way)
        return None, Effort()
    old_pd = seed.tr.pd
    if old_pd is not None and needs_dynamics(tr.quantities) and np.isnan(old_pd.m).any():
        return None, Effort()           # (the old plan's rows were kinematic: no dynamics)
    rem = remainder_problem(tr, seed=seed.tr)
    if rem is None:
        return None, Effort()
    from .solvers.banded import MappedWarm       # (the banded solver's own warm start)
    rem_tr, z0, point_of = rem
    x_t = float(getattr(rem_tr.path, "x_t"))
    # the plan's own unit of b: b = s_dot^2 in v is b(u) / x_t^2, so in the unit
    # seed.scale / x_t^2 the plan's motion has its scaled values of before (and there is no
    # bisection for the remainder's kappa)
    rem_tr = replace(rem_tr, scale=seed.scale / x_t ** 2)
    k_new = rem_tr.time_scale()
    warm = MappedWarm(seed.warm, point_of, float(np.sqrt(k_new / seed.scale)),
                      b_ratio=seed.scale / (x_t ** 2 * k_new))
    solved = _solve_refined(rem_tr, constrained, z0, warm0=warm, fallback=False,
                            dense_from=None if seed.dense is None else (seed.dense, x_t))
    held = solved.status is Status.OPTIMAL and (
        solved.dense is None
        or float(solved.dense.worst.max()) <= 1.0 + tr.options.dense_tolerance)
    return (solved if held else None), solved.effort


def _same_given_path(old: Transcription, new: Transcription) -> bool:
    """Whether the re-plan ``new`` (its path the sub-path of a path from its start) is on the
    path the plan of ``old`` was given (that path itself, or a sub-path of it)."""
    sub = new.path.base
    if not isinstance(sub, SubPath):
        return False
    given = old.path.base
    if isinstance(given, SubPath) and old.span != (0.0, 1.0):
        given = given.base
    return sub.base is given


def _seeded(robot: Robot, path: Path, bounds: Bounds, method: Method | str,
            extra: Iterable[Quantity | str], options: PlanOptions, ends: Ends,
            span: tuple[float, float], cons: tuple[PathConstraint, ...]
            ) -> tuple[Plan | None, Effort]:
    """The plan of a re-plan from a state of a plan with a :class:`Seed`, solved on that
    plan's own points before any fresh transcription (:func:`_from_seed`; the inputs
    validated, the path not checked again: it is the sub-path of a path that plan checked),
    or None with the effort spent (the re-plan then goes the usual way)."""
    start = ends[0]
    if start is None or not isinstance(getattr(start.origin, "seed", None), Seed):
        return None, Effort()
    ctx = replace(transcribe(robot, path, bounds, method, extra=extra, options=options,
                             start=start, end=ends[1], constraints=cons, check=False,
                             rows=False), span=span)
    solved, spent = _from_seed(ctx, ctx.quantities)
    if solved is None:
        return None, spent
    tr, sol = solved.tr, solved.sol
    return _finish(tr, Status.OPTIMAL, PiecewiseQuartic(tr.grid, sol.z), solved.effort,
                   sol.message + ON_SEED, obj=sol.objective, resampled=solved.dense,
                   solver=sol.solver, seed=_seed_of(solved)), spent


#: what a plan's message says of a re-plan solved on its plan's own NLP
ON_SEED = ("; re-planned on the remainder of its plan's own points, warm from that plan's "
           "final iterate")


def _seed_of(solved: _Solved) -> Seed | None:
    """The :class:`Seed` of an optimal banded solve: its transcription (the start's
    origin dropped: a seed keeps no chain of the plans before it) and final iterate, in
    the time scale the solve ran in (the transcription's before refinement)."""
    sol = solved.sol
    if sol.solver != "banded" or sol.warm is None:
        return None
    tr = solved.tr
    return Seed(replace(tr, start=replace(tr.start, origin=None)), sol.warm,
                solved.base.time_scale(), solved.sampled)


def _plan_grid(robot: Robot, path: Path, bounds: Bounds, method: Method | str,
               extra: Iterable[Quantity | str], options: PlanOptions,
               ends: Ends = (None, None), span: tuple[float, float] = (0.0, 1.0),
               cons: tuple[PathConstraint, ...] = ()) -> Plan:
    """One plan on the grid ``options.grid`` (``span``: :attr:`Transcription.span`)."""
    # (grid="auto" doubles N: a re-plan on the old plan's points has no N of its own)
    return _plan_grid_tr(robot, path, bounds, method, extra, options, ends, span, cons,
                         seeded=False)[0]


def _plan_grid_tr(robot: Robot, path: Path, bounds: Bounds, method: Method | str,
                  extra: Iterable[Quantity | str], options: PlanOptions,
                  ends: Ends = (None, None), span: tuple[float, float] = (0.0, 1.0),
                  cons: tuple[PathConstraint, ...] = (), seeded: bool = True
                  ) -> tuple[Plan, Transcription | None]:
    """:func:`_plan_grid`, and the transcription it began from (the bounds as given, the
    grid's own evaluation points: the accuracy estimate's coarse grid reuses its
    dynamics; None for a re-plan solved on its plan's own points, :func:`_seeded`)."""
    if seeded:
        p, spent = _seeded(robot, path, bounds, method, extra, options, ends, span, cons)
        if p is not None:
            return p, None
    else:
        spent = Effort()
    tr = replace(transcribe(robot, path, bounds, method, extra=extra, options=options,
                            start=ends[0], end=ends[1], constraints=cons), span=span)
    return _plan_on(tr, spent), tr


def _plan_on(tr: Transcription, spent: Effort = Effort()) -> Plan:
    """The plan of the fresh transcription ``tr``: the checks before solving, the solve
    with refinement, then the certificate or the verification."""
    inf = static_check(tr) or screened(tr)
    if inf is not None:
        return _finish(tr, Status.INFEASIBLE, None, spent, "infeasible before solving", inf)
    constrained = tr.quantities
    solved, note = _solve_boundary(tr, constrained, spent)
    tr, sol = solved.tr, solved.sol
    if solved.status is Status.OPTIMAL:
        if tr.options.solver == "global" or tr.options.bound:
            return _certified(solved, tr.options)
        # an optimal exit always comes right after the dense resampling of this solution
        seed = _seed_of(solved)
        return _finish(tr, Status.OPTIMAL, PiecewiseQuartic(tr.grid, sol.z), solved.effort,
                       sol.message + note, obj=sol.objective,
                       resampled=solved.dense,
                       solver=sol.solver, seed=seed)
    # every non-optimal status names the most violated bound at the solver's last iterate
    bq = PiecewiseQuartic(tr.grid, sol.z)
    reason = f"{_SOLVER_NAMES.get(sol.solver, sol.solver)}: {sol.message}"
    moving = [f"{w} state (s_dot = {st.s_dot:.6g})" for w, st in (("start", tr.start),
                                                                   ("end", tr.end))
              if not st.is_rest]
    if moving and solved.status is Status.INFEASIBLE:
        reason += (f"; no motion from the {' to the '.join(moving)} was found within the "
                   f"bounds, also with them widened by {NO_SLACK:g} of their half-width (the "
                   f"state is within them, but e.g. too fast to stop in time, or on the "
                   f"braking phase of a time-optimal plan, whose continuation meets the "
                   f"bounds only to that plan's discretisation error)")
    inf = worst_violation(tr.bound_rows, bq, tr.u, tr.s, tr.robot, reason)
    ok_b = bool(np.all(bq.states(tr.grid.gauss(16)[0])[0] > 0))
    return _finish(tr, solved.status, bq if ok_b else None, solved.effort, sol.message, inf,
                   solver=sol.solver)
