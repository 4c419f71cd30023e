"""The planning pipeline end to end: robot + path + bounds + method -> :class:`Plan`.

Strategy of the local solve (documented in docs/method.md):

1. the path is re-timed by :class:`EndClusteredPath` with contact order p = the highest time
   derivative the method bounds (2 for R, 4 for IC and ED), so b(u) is smooth and positive;
2. rest-to-rest feasibility is checked before solving: at both ends the robot is at rest, so
   every acceleration-level quantity equals its static value (motor angle q + K^-1 g, motor
   torque g ...) and must lie within its bound; a violation is an ``INFEASIBLE`` status
   naming the bound, joint and s;
3. the initial guess is feasible: the constant b(u) = kappa (a smooth rest-to-rest motion
   with u' constant), with kappa the largest value for which every bound holds;
4. IPOPT solves the NLP with constraints at the nodes, the interval midpoints and (because
   the coefficients of the higher derivatives of b vanish at the ends of the re-timed path)
   on a finer sampling of the first and last intervals;
5. the plan is verified on a dense resampling; points where a bound is exceeded by more than
   ``PEAK_TOLERANCE`` are added to the constraint sampling and the NLP is re-solved from
   the previous solution (at most ``refinements`` times).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Iterable, Mapping

import numpy as np

from .constraints import (METHOD_OPTIONAL, METHOD_QUANTITIES, Bounds, CanonicalConstraint, Constraint,
                          Method, constraints_for)
from .dynamics import project_dynamics
from .errors import InvalidInputError, PathError
from .path import EndClusteredPath, Path, check_s
from .quantities import Quantity, evaluate
from .result import (PEAK_TOLERANCE, Certificate, Infeasibility, Plan, Status,
                     dense_resampling, normalised)
from .robot import Robot
from .solver import SolveOutcome, solver_for
from .transcription import Grid, PiecewiseQuartic

__all__ = ["PlanOptions", "plan", "transcribe", "Transcription", "TIME_DERIVATIVE_ORDER"]

#: highest time derivative of q each quantity involves; the largest over the bounded ones is
#: the end contact order p of the re-timed path.  The first p - 1 derivatives of s vanish at
#: both ends; a quantity of order p may jump there, as the link acceleration does in R (and
#: the motor velocity when it is bounded without the motor torque): for such a bound set the
#: infimum of T is only approached with that jump, and formulation.md §4's end conditions
#: on the higher derivatives cost no time in the limit
TIME_DERIVATIVE_ORDER = {
    Quantity.LINK_VELOCITY: 1, Quantity.LINK_ACCELERATION: 2, Quantity.LINK_JERK: 3,
    Quantity.LINK_SNAP: 4, Quantity.ELASTIC_TORQUE: 2, Quantity.ELASTIC_DEFLECTION: 2,
    Quantity.MOTOR_ANGLE: 2, Quantity.MOTOR_VELOCITY: 3, Quantity.MOTOR_ACCELERATION: 4,
    Quantity.MOTOR_TORQUE: 4, Quantity.RIGID_TORQUE: 2,
}


@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`plan` (defaults are the documented ones)."""

    grid: int = 150                 #: N, number of grid intervals
    end_intervals: int = 5          #: intervals at each end sampled finely
    end_points: int = 8             #: sub-intervals of each of those
    refinements: int = 3            #: verification-driven re-solves at most
    midpoints: bool = True          #: also constrain the interval midpoints
    ipopt: Mapping[str, object] = field(default_factory=dict)
    solver: str = "local"           #: "local" (IPOPT) or "global" (IPOPT, then SCIP)
    bound: bool = False             #: also certify a lower bound on T (convex relaxation)
    time_limit: float = 60.0        #: s, SCIP's time limit with solver="global"
    gap: float = 1e-3               #: relative gap at which SCIP stops
    progress: bool = False          #: live progress line of SCIP on stderr

    def validated(self) -> "PlanOptions":
        if not isinstance(self.grid, (int, np.integer)) or self.grid < 8:
            raise InvalidInputError("grid", "number of grid intervals must be an integer "
                                    ">= 8", value=self.grid)
        if self.end_intervals < 0:
            raise InvalidInputError("end_intervals", "must be >= 0", value=self.end_intervals)
        if self.end_points < 1:
            raise InvalidInputError("end_points", "must be >= 1", value=self.end_points)
        if not isinstance(self.refinements, (int, np.integer)) or self.refinements < 0:
            raise InvalidInputError("refinements", "must be an integer >= 0",
                                    value=self.refinements)
        if self.solver not in ("local", "global"):
            raise InvalidInputError("solver", "use 'local' or 'global'", value=self.solver)
        if not (isinstance(self.time_limit, (int, float)) and self.time_limit > 0):
            raise InvalidInputError("time_limit", "must be a positive number of seconds",
                                    value=self.time_limit)
        if not (isinstance(self.gap, (int, float)) and 0 <= self.gap < 1):
            raise InvalidInputError("gap", "relative gap must be in [0, 1)", value=self.gap)
        return self


def _eval_points(grid: Grid, opts: PlanOptions, extra: np.ndarray | None = None) -> np.ndarray:
    pts = [grid.u] + ([grid.midpoints()] if opts.midpoints else [])
    K, S = min(opts.end_intervals, grid.N // 4), opts.end_points
    for j in list(range(K)) + list(range(grid.N - K, grid.N)):
        pts.append(grid.u[j] + grid.h[j] * np.arange(1, S) / S)
    if extra is not None:
        pts.append(extra)
    return np.unique(np.round(np.concatenate(pts), 14))


def _canonical(robot: Robot, path: EndClusteredPath, cons: list[Constraint],
               u: np.ndarray) -> list[CanonicalConstraint]:
    pd = project_dynamics(robot, path, u)
    s = path.phi(u)              # bounds tabulated in s are read at the original coordinate
    return [c.canonical(pd, robot, s) for c in cons]


def _static_check(canon: list[CanonicalConstraint], u: np.ndarray, s: np.ndarray,
                  joint_names: list[str]) -> Infeasibility | None:
    """At rest (both ends) every quantity takes its static value (constant coefficient)."""
    ends = [0, u.size - 1]
    for c in canon:
        for e in ends:
            static = 0.0 * c.form.coeffs[e, :, 0] if c.form.sqrt_b else c.form.coeffs[e, :, 0]
            for i, v in enumerate(static):
                if not (c.lower[e, i] <= v <= c.upper[e, i]):
                    return Infeasibility(c.quantity.value, joint_names[i], float(s[e]),
                                         float(v), float(c.lower[e, i]), float(c.upper[e, i]),
                                         "static value at rest, before solving")
    return None


def _constant_guess(canon: list[CanonicalConstraint], u: np.ndarray) -> float:
    """Largest kappa with b = kappa, a = 0 feasible everywhere (0 if none down to 1e-12)."""
    zero = np.zeros(u.size)

    def feasible(k: float) -> bool:
        b = np.full(u.size, k)
        return all(np.all((v := evaluate(c.form, b, zero, zero, zero)) >= c.lower)
                   and np.all(v <= c.upper) for c in canon)

    k = 1e6
    while k > 1e-12 and not feasible(k):
        k /= 4.0
    if k <= 1e-12:
        return 0.0
    lo, hi = k, 4.0 * k
    for _ in range(20):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return lo


def _worst_violation(canon: list[CanonicalConstraint], b: PiecewiseQuartic, u: np.ndarray,
                     s: np.ndarray, joint_names: list[str], reason: str) -> Infeasibility:
    st = b.states(u)
    best = None
    for c in canon:
        v = evaluate(c.form, *st)
        r = normalised(v, c.lower, c.upper)
        e, i = np.unravel_index(np.argmax(r), r.shape)
        if best is None or r[e, i] > best[0]:
            best = (r[e, i], Infeasibility(c.quantity.value, joint_names[i], float(s[e]),
                                           float(v[e, i]), float(c.lower[e, i]),
                                           float(c.upper[e, i]), reason))
    assert best is not None
    return best[1]


_OUTCOME_STATUS = {
    SolveOutcome.OPTIMAL: Status.OPTIMAL, SolveOutcome.INFEASIBLE: Status.INFEASIBLE,
    SolveOutcome.ITERATION_LIMIT: Status.ITERATION_LIMIT,
    SolveOutcome.TIME_LIMIT: Status.TIME_LIMIT, SolveOutcome.FAILURE: Status.SOLVER_FAILURE,
}


@dataclass
class Transcription:
    """The NLP data of one planning problem: validated inputs, the re-timed path, the grid,
    the constraint sampling points u and the canonical constraints there."""

    robot: Robot
    bounds: Bounds
    method: Method
    options: PlanOptions
    constraints: list[Constraint]
    path: EndClusteredPath
    grid: Grid
    u: np.ndarray
    canon: list[CanonicalConstraint]

    @property
    def s(self) -> np.ndarray:
        return self.path.phi(self.u)

    def resample(self, extra_u: np.ndarray | None) -> "Transcription":
        """The same problem constrained also at ``extra_u``."""
        u = _eval_points(self.grid, self.options, extra_u)
        return replace(self, u=u, canon=_canonical(self.robot, self.path, self.constraints, u))

    def kappa(self) -> float:
        """The largest constant b(u) with every bound satisfied (:func:`_constant_guess`)."""
        return _constant_guess(self.canon, self.u)

    def constant_guess(self) -> np.ndarray:
        """The feasible start: b(u) = 0.9 kappa, a = w = 0."""
        z = np.zeros(self.grid.n_z)
        z[: self.grid.N + 1] = max(0.9 * self.kappa(), 1e-6)
        return z


def transcribe(robot: Robot, path: Path, bounds: Bounds, method: Method | str = Method.ED, *,
               extra: Iterable[Quantity | str] = (),
               options: PlanOptions | None = None) -> Transcription:
    """Validate the inputs (typed errors) and build the problem's :class:`Transcription`."""
    opts = (options or PlanOptions()).validated()
    method = Method.parse(method)
    if not isinstance(robot, Robot):
        raise InvalidInputError("robot", "expected a flextopp Robot", value=type(robot).__name__)
    if not isinstance(path, Path):
        raise PathError("path", "object does not follow the Path protocol (n, __call__(s, "
                        "order))", value=type(path).__name__)
    if path.n != robot.n:
        raise PathError("path", f"path has {path.n} joints, robot {robot.name} has {robot.n}",
                        value=path.n)
    check_s(np.array([0.0, 1.0]))
    bounds = bounds.validated(robot)
    try:
        extra_q = [Quantity(q) for q in extra]
    except ValueError as exc:
        raise InvalidInputError("extra", f"unknown quantity; known: "
                                f"{[q.value for q in Quantity]}", value=list(extra)) from exc
    optional = tuple(q for q in METHOD_OPTIONAL.get(method, ()) if bounds.get(q) is not None)
    quantities = tuple(dict.fromkeys(METHOD_QUANTITIES[method] + optional + tuple(extra_q)))
    cons = constraints_for(quantities, bounds)
    order = max(TIME_DERIVATIVE_ORDER[c.quantity] for c in cons)
    rpath = EndClusteredPath(path, order)
    grid = Grid.uniform(opts.grid)
    u = _eval_points(grid, opts)
    return Transcription(robot=robot, bounds=bounds, method=method, options=opts,
                         constraints=cons, path=rpath, grid=grid, u=u,
                         canon=_canonical(robot, rpath, cons, u))


_GLOBAL_STATUS = {
    SolveOutcome.OPTIMAL: Status.OPTIMAL, SolveOutcome.INFEASIBLE: Status.SOLVER_FAILURE,
    SolveOutcome.ITERATION_LIMIT: Status.ITERATION_LIMIT,
    SolveOutcome.TIME_LIMIT: Status.TIME_LIMIT, SolveOutcome.FAILURE: Status.SOLVER_FAILURE,
}


def _certify(tr: Transcription, base: Transcription, z: np.ndarray, objective: float,
             opts: PlanOptions) -> tuple[Certificate, np.ndarray | None, Status, str]:
    """Lower bound on T (and, with solver="global", SCIP's branch-and-bound) for the
    problem whose local optimum is ``z``.  Returns the certificate, a better z if SCIP found
    one, the status of the plan and a message.

    Boxes: :func:`flextopp.relaxation.linear_boxes` with the cut-off T <= objective
    (1 + 1e-6).  Bound: the convex relaxation on those boxes
    (:func:`flextopp.relaxation.lower_bound`), and with solver="global" the larger of it and
    SCIP's dual bound.  The relaxation is built on ``base``, the transcription before
    verification-driven refinement: it has a subset of the constraint points of ``tr``, so
    its bound holds for ``tr`` too, and it leaves out the clusters of added points that
    make the LP badly conditioned."""
    from .global_solver import solve_global_isolated
    from .lifted import lift
    from .relaxation import linear_boxes, lower_bound

    t0 = time.perf_counter()
    cut = objective * (1 + 1e-6)
    prog0 = lift(base.grid, base.u, base.canon)
    boxes0 = linear_boxes(prog0, cut, prog0.coefficients(z))
    root = lower_bound(prog0, boxes0)[0]
    if opts.solver != "global":
        gap = (objective - root) / objective if np.isfinite(root) else 1.0
        cert = Certificate(solver="relaxation", lower_bound=float(root),
                           gap=float(max(0.0, gap)), root_bound=float(root), nodes=0,
                           seconds=time.perf_counter() - t0, status="relaxation solved"
                           if np.isfinite(root) else "relaxation LP failed")
        return cert, None, Status.OPTIMAL, f"lower bound by convex relaxation " \
            f"{root:.6g} s"
    if tr.u.size == base.u.size:          # no refinement points: the same program
        prog, boxes = prog0, boxes0
    else:
        prog = lift(tr.grid, tr.u, tr.canon)
        boxes = linear_boxes(prog, cut, prog.coefficients(z))
    g = solve_global_isolated(prog, boxes, z, time_limit=opts.time_limit, gap=opts.gap,
                              progress=opts.progress)
    lb = max(root, g.lower_bound if abs(g.lower_bound) < 1e19 else -np.inf)
    # an incumbent of SCIP's less than 1e-6 below the local objective is the same point
    # to SCIP's feasibility tolerance; only a clearly better one replaces the local plan
    better = g.z is not None and g.objective < objective * (1 - 1e-6)
    ref = g.objective if better else objective
    cert = Certificate(solver="global", lower_bound=float(lb),
                       gap=float(max(0.0, (ref - lb) / ref)) if np.isfinite(lb) else 1.0,
                       root_bound=float(max(root, g.root_bound if abs(g.root_bound) < 1e19
                                            else -np.inf)),
                       nodes=g.nodes, seconds=time.perf_counter() - t0, status=g.message)
    status = _GLOBAL_STATUS[g.outcome]
    if g.outcome is SolveOutcome.INFEASIBLE:
        # the local optimum is feasible, so "infeasible" can only be numerical trouble
        msg = "SCIP reported the problem infeasible although the local plan is feasible"
    else:
        msg = f"{g.message}, gap {100 * cert.gap:.3g} %"
    return cert, g.z if better else None, status, msg


def plan(robot: Robot, path: Path, bounds: Bounds, method: Method | str = Method.ED, *,
         extra: Iterable[Quantity | str] = (), options: PlanOptions | None = None) -> Plan:
    """Time-optimal motion of ``robot`` along ``path`` within ``bounds``, from rest to rest
    (the first p - 1 time derivatives of s vanish at both ends, p the highest derivative
    order the bounds involve: 4 for IC and ED, 2 for R; see TIME_DERIVATIVE_ORDER).

    ``method`` selects the constrained quantities (R, IC or ED, formulation.md §4); ``extra``
    adds more (e.g. ``["link_jerk"]`` with ED).  Invalid input raises a typed error before
    any solving; an infeasible problem returns a plan with ``status == INFEASIBLE`` and
    ``infeasibility`` naming the bound, joint and path coordinate.
    """
    tr = transcribe(robot, path, bounds, method, extra=extra, options=options)
    opts, grid, names = tr.options, tr.grid, tr.robot.joint_names
    constrained = tuple(c.quantity for c in tr.constraints)

    def result(status: Status, b: PiecewiseQuartic | None, secs: float, iters: int, msg: str,
               inf: Infeasibility | None = None, obj: float = float("nan"),
               resampled: tuple[np.ndarray, dict[str, np.ndarray]] | None = None) -> Plan:
        p = Plan(method=tr.method, status=status,
                 duration=float("nan") if b is None else b.duration, robot=tr.robot,
                 path=tr.path, bounds=tr.bounds, constrained=constrained, b=b,
                 solve_seconds=secs, iterations=iters, message=msg, infeasibility=inf,
                 objective=obj)
        if b is None:
            return p
        ver = p.verify(resampled)
        if not ver.ok:
            # every status that returns a trajectory says when it exceeds a bound
            q, r = ver.worst_constrained
            status = Status.BOUND_EXCEEDED if status is Status.OPTIMAL else status
            msg = f"{msg}; dense peak of {q} is {r:.4f} > 1 + {PEAK_TOLERANCE}"
        return replace(p, status=status, message=msg, verification=ver)

    inf = _static_check(tr.canon, tr.u, tr.s, names)
    if inf is not None:
        return result(Status.INFEASIBLE, None, 0.0, 0, "infeasible at rest", inf)

    z = tr.constant_guess()
    base = tr
    total_secs, total_iter = 0.0, 0
    extra_u: np.ndarray | None = None
    sol = None
    dense = None
    for it in range(opts.refinements + 1):
        solver = solver_for(grid, tr.u, tr.canon, dict(opts.ipopt))
        sol = solver.solve(tr.canon, z)
        total_secs += sol.seconds
        total_iter += sol.iterations
        status = _OUTCOME_STATUS[sol.outcome]
        if status is not Status.OPTIMAL:
            break
        z = sol.z
        # verification-driven refinement: add dense points that exceed a bound
        ud, vals, worst = dense = dense_resampling(PiecewiseQuartic(grid, z), tr.robot, tr.path,
                                                   tr.bounds, constrained)
        bad = worst > 1.0 + PEAK_TOLERANCE / 2
        if not bad.any() or it == opts.refinements:
            break      # (tr stays the transcription this solution was computed on)
        extra_u = ud[bad] if extra_u is None else np.concatenate([extra_u, ud[bad]])
        tr = tr.resample(extra_u)
    assert sol is not None
    bq = PiecewiseQuartic(grid, sol.z)
    if status is Status.OPTIMAL and (opts.solver == "global" or opts.bound):
        cert, z_glob, gstatus, gmsg = _certify(tr, base, sol.z, sol.objective, opts)
        obj, msg = sol.objective, f"{sol.message}; {gmsg}"
        if z_glob is not None:
            # SCIP found a better point: polish it with IPOPT in its basin and keep it if
            # the polished point is optimal and better than the local plan
            pol = solver_for(grid, tr.u, tr.canon, dict(opts.ipopt)).solve(tr.canon, z_glob)
            total_secs += pol.seconds
            total_iter += pol.iterations
            if pol.outcome is SolveOutcome.OPTIMAL and pol.objective < sol.objective:
                bq = PiecewiseQuartic(grid, pol.z)
                obj = pol.objective
                msg += "; incumbent improved by branch-and-bound"
                dense = None
        p = result(gstatus, bq, total_secs, total_iter, msg, obj=obj,
                   resampled=None if dense is None else dense[:2])
        if np.isfinite(obj) and obj > 0:
            cert = replace(cert, gap=max(0.0, (obj - cert.lower_bound) / obj))
        return replace(p, certificate=cert)
    if status is Status.OPTIMAL:
        # an optimal exit always comes right after the dense resampling of this solution
        return result(status, bq, total_secs, total_iter, sol.message, obj=sol.objective,
                      resampled=None if dense is None else dense[:2])
    # every non-optimal status names the most violated bound at IPOPT's last iterate
    inf = _worst_violation(tr.canon, bq, tr.u, tr.s, names, f"IPOPT: {sol.message}")
    ok_b = bool(np.all(bq.states(grid.gauss(16)[0])[0] > 0))
    return result(status, bq if ok_b else None, total_secs, total_iter, sol.message, inf)
