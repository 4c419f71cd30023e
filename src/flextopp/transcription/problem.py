"""The NLP data of one planning problem: inputs validated, the re-timed path, the grid, the
constraint sampling points and the canonical constraints there (:class:`Transcription`);
a re-plan's problem on the remainder of the plan it starts from (:func:`remainder_problem`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Callable, Iterable

import numpy as np

from ..core.constraints import (Bound, Bounds, CanonicalConstraint, Method,
                                QuantityConstraint, constraints_for, method_quantities)
from ..core.path_constraints import Constraint as PathConstraint
from ..core.dynamics import (ProjectedDynamics, path_jet, project_dynamics_sampled,
                             rescaled_dynamics, take_dynamics)
from ..core.monomials import FACTORS, INDEX
from ..core.elastic import SpringForm, SpringRows
from ..core.quantities import LinearForm, Quantity, needs_dynamics
from ..errors import InvalidInputError, PathError
from ..model.robot import Robot
from ..options import PlanOptions
from ..path import EndClusteredPath, Path, check_s
from ..path.states import REST, PathState, RemainderRetiming, SubPath
from .presolve import drop_implied, drop_implied_motors
from .boundary import (SampledMotion, admit_boundary, boundary_rows, fixed_count,
                       retimed_state)
from .quartic import Grid, PiecewiseQuartic, fit_spline, quartic_basis
from .screening import check_path

#: a bound the transcription turns into rows: a built-in quantity's, or a user or Cartesian
#: constraint (:mod:`flextopp.core.path_constraints`)
AnyConstraint = QuantityConstraint | PathConstraint

__all__ = ["AnyConstraint", "path_constraints", "Transcription", "transcribe", "TIME_DERIVATIVE_ORDER", "eval_points",
           "scaled_constraints", "remainder_problem", "REMAINDER_MIN_H"]


#: highest time derivative of q each quantity involves; the largest over the bounded ones is
#: the end contact order p of the re-timed path.  The first p - 1 derivatives of s vanish at
#: both ends; a quantity of order p may jump there, as the link acceleration does in R (and
#: the motor velocity when it is bounded without the motor torque): for such a bound set the
#: infimum of T is only approached with that jump, and docs/formulation.md §4's end conditions
#: on the higher derivatives cost no time in the limit
TIME_DERIVATIVE_ORDER = {
    Quantity.LINK_VELOCITY: 1, Quantity.LINK_ACCELERATION: 2, Quantity.LINK_JERK: 3,
    Quantity.LINK_SNAP: 4, Quantity.ELASTIC_TORQUE: 2, Quantity.ELASTIC_DEFLECTION: 2,
    Quantity.MOTOR_ANGLE: 2, Quantity.MOTOR_VELOCITY: 3, Quantity.MOTOR_ACCELERATION: 4,
    Quantity.MOTOR_TORQUE: 4, Quantity.RIGID_TORQUE: 2,
}



#: the range searched for the constant start b = kappa: u' from 1e-20 to 1e20 per second
KAPPA_MIN, KAPPA_MAX = 1e-40, 1e40


def eval_points(grid: Grid, opts: PlanOptions, extra: np.ndarray | None = None) -> np.ndarray:
    pts = [grid.u] + ([grid.midpoints()] if opts.midpoints else [])
    K, S = min(opts.end_intervals, grid.N // 4), opts.end_points
    for j in list(range(K)) + list(range(grid.N - K, grid.N)):
        pts.append(grid.u[j] + grid.h[j] * np.arange(1, S) / S)
    if extra is not None:
        pts.append(extra)
    return np.unique(np.round(np.concatenate(pts), 14))


def _dynamics(robot: Robot, path: EndClusteredPath, cons: list[AnyConstraint],
              u: np.ndarray) -> ProjectedDynamics:
    """What the rows of ``cons`` need at ``u``: the path-projected dynamics, or the path's
    jet alone when every bound is on link quantities."""
    kinematic = not needs_dynamics(c.quantity for c in cons)
    return (path_jet(robot, path, u) if kinematic
            else project_dynamics_sampled(robot, path, u, fallback=7))


def _canonical(robot: Robot, path: EndClusteredPath, cons: list[AnyConstraint],
               u: np.ndarray, start: PathState = REST,
               end: PathState = REST, pd: ProjectedDynamics | None = None
               ) -> list[CanonicalConstraint]:
    """The canonical rows of the bounds at ``u``, then (ends in motion) the boundary rows;
    ``pd``: :func:`_dynamics` at ``u`` when already computed."""
    if pd is None:
        pd = _dynamics(robot, path, cons, u)
    s = path.phi(u)              # bounds tabulated in s are read at the original coordinate
    out = admit_boundary([c.canonical(pd, robot, s) for c in cons], path, start, end)
    if not robot.has_pairs:     # (its tau_e intervals are per joint, not per motor)
        out = drop_implied(out, pd.q, robot.springs)
    elif not robot.scheduled:   # (per motor, in the pair's own deflection)
        cols = robot.motor_joints
        out = drop_implied_motors(out, pd.q[:, cols], cols, robot.motor_offsets)
    rows = boundary_rows(path, u, start, end)
    return out if rows is None else out + [rows]


#: length in u of the blend of the constant start guess toward a boundary state in motion
BLEND = 0.3


def _hermite(x: np.ndarray, left: list[float], right: list[float]) -> np.ndarray:
    """The degree-7 polynomial on x in [0, 1] with value and first three derivatives
    ``left`` at 0 and ``right`` at 1."""
    from math import factorial
    A = np.zeros((8, 8))
    for d in range(4):
        A[d, d] = factorial(d)                       # at 0 only the x^d term survives
        for k in range(d, 8):
            A[4 + d, k] = factorial(k) / factorial(k - d)
    coef = np.linalg.solve(A, np.array(left + right, dtype=float))
    return np.polynomial.Polynomial(coef)(x)



def _constant_guess(canon: list[CanonicalConstraint], u: np.ndarray) -> float:
    """Largest kappa with b = kappa, a = 0 feasible everywhere (0 if none in
    [KAPPA_MIN, KAPPA_MAX]).  The search starts at 1 and moves by factors of 4, then bisects
    geometrically to 1e-12 relative: the result scales exactly with the units of the bounds
    (bounds of a time-scaled problem give kappa times the square of the scale)."""
    # with b = k constant and a = 0 a row is C_1 + C_b k + C_bb k^2 (times sqrt(k) for a
    # velocity-level row): the three coefficient arrays are all the search needs
    # (all rows flattened into one set of arrays: one vectorised test per trial k, the same
    # arithmetic element by element as row by row)
    if not canon:
        return KAPPA_MAX
    springs = [c for c in canon if isinstance(c.form, SpringForm)]
    lin = [(c.form, c) for c in canon if isinstance(c.form, LinearForm)]
    if lin:
        c0, c1, c2, lower, upper = (np.concatenate([a.ravel() for a in arrs]) for arrs in zip(
            *[(f.coeffs[:, :, INDEX["1"]], f.coeffs[:, :, INDEX["b"]],
               f.coeffs[:, :, INDEX["b*b"]], c.lower, c.upper) for f, c in lin]))
        sq = np.concatenate([np.full(c.lower.size, f.sqrt_b) for f, c in lin])
    if springs:
        # the spring rows at b = k, a = 0: each inner form is c0 + k c1 + k^2 c2 (times
        # sqrt(k)), then h once per joint's elastic torque (core/elastic.SpringRows)
        fams = [(f, j) for f in (c.form for c in springs) if isinstance(f, SpringForm)
                for j in range(f.width)]
        srows = SpringRows(fams)
        s_lo = np.stack([c.lower[:, j] for c in springs for j in range(c.form.width)], axis=1)
        s_hi = np.stack([c.upper[:, j] for c in springs for j in range(c.form.width)], axis=1)
        i0, i1, i2 = INDEX["1"], INDEX["b"], INDEX["b*b"]
        sc0, sc1, sc2 = (srows.C[:, :, i] for i in (i0, i1, i2))

    # where a trial k failed, the next trial tests first the row (of the spring rows: the
    # point) that failed by most: most trials of the bisection that fail fail there too,
    # and the answer is the same (a test of one row first, then of all)
    lin_seen = np.zeros(0, dtype=np.int64)
    spr_seen: tuple[np.ndarray, Any] | None = None

    def lin_values(k: float, at: np.ndarray | slice) -> np.ndarray:
        v = c0[at] + k * (c1[at] + k * c2[at])
        return np.where(sq[at], v * np.sqrt(k), v)

    def spring_inner(k: float, at: np.ndarray | slice) -> np.ndarray:
        inner = sc0[at] + k * (sc1[at] + k * sc2[at])
        return np.where(srows.sq[None, :], inner * np.sqrt(k), inner)

    def feasible(k: float) -> bool:
        nonlocal lin_seen, spr_seen
        if lin:
            if lin_seen.size:
                v = lin_values(k, lin_seen)
                if not (np.all(v >= lower[lin_seen]) and np.all(v <= upper[lin_seen])):
                    return False
            v = lin_values(k, slice(None))
            bad = ~((v >= lower) & (v <= upper))        # (NaN fails, as it always did)
            if bad.any():
                lin_seen = np.array([_most_violated(v, lower, upper, bad)])
                return False
        if springs:
            if spr_seen is not None:
                pts, sub = spr_seen
                v = sub.values(spring_inner(k, pts))
                if not (np.all(v >= s_lo[pts]) and np.all(v <= s_hi[pts])):
                    return False
            v = srows.values_from_inner(spring_inner(k, slice(None)))
            bad = ~((v >= s_lo) & (v <= s_hi))
            if bad.any():
                if srows.compiled is not None:
                    pts = np.array([_most_violated(v, s_lo, s_hi, bad) // v.shape[1]])
                    spr_seen = (pts, srows.compiled.at(pts))
                return False
        return True

    k = 1.0
    if feasible(k):
        while k < KAPPA_MAX and feasible(4.0 * k):
            k *= 4.0
        if k >= KAPPA_MAX:
            return KAPPA_MAX
    else:
        while k > KAPPA_MIN and not feasible(k):
            k /= 4.0
        if k <= KAPPA_MIN:
            return 0.0
    lo, hi = k, 4.0 * k
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return float(lo)


def _most_violated(v: np.ndarray, lo: np.ndarray, hi: np.ndarray, bad: np.ndarray) -> int:
    """The flat index of the value of ``v`` farthest outside [lo, hi] (a value that is not a
    number first) among the ``bad`` ones."""
    over = np.where(bad, np.maximum(lo - v, v - hi), -np.inf)
    return int(np.argmax(np.where(np.isnan(over) & bad, np.inf, over)))


@dataclass
class Transcription:
    """The NLP data of one planning problem: validated inputs, the re-timed path, the grid,
    the constraint sampling points u and the canonical constraints there."""

    robot: Robot
    bounds: Bounds
    method: Method
    options: PlanOptions
    constraints: list[AnyConstraint]
    path: EndClusteredPath
    grid: Grid
    u: np.ndarray
    canon: list[CanonicalConstraint]
    #: time.perf_counter() by which every solve of this problem must end (options.time_limit
    #: after transcription)
    deadline: float = float("inf")
    #: the boundary states (rest by default; in the coordinate of ``path.base``)
    start: PathState = REST
    end: PathState = REST
    #: the projected dynamics (or the path's jet) at ``u`` the rows were built from: a
    #: resampling or a widening reuses them and projects only at points it adds
    pd: ProjectedDynamics | None = field(default=None, repr=False, compare=False)
    #: the part [s0, s1] of the path given to plan() that ``path.base`` covers (a re-plan
    #: from s0 > 0): where the plan reports s
    span: tuple[float, float] = (0.0, 1.0)
    #: the user and Cartesian constraints as given, when ``constraints`` holds them widened
    #: (:meth:`relaxed`): a plan is verified against these, as against ``bounds``
    given_constraints: tuple[PathConstraint, ...] | None = None
    #: the points are not the grid's own (a re-plan on its plan's points,
    #: :func:`remainder_problem` with ``seed``): a refinement adds its points to them
    own_points: bool = field(default=True, compare=False)
    #: the unit of b the solvers see, where it is not kappa (:meth:`time_scale`)
    scale: float | None = field(default=None, compare=False)
    #: applied to the rows after every rebuild of them (:meth:`resample`, :meth:`relaxed`):
    #: a seeded re-plan's start rows (:func:`seeded_start_rows`)
    rows_hook: Callable[["Transcription"], "Transcription"] | None = field(
        default=None, repr=False, compare=False)

    def _hooked(self) -> "Transcription":
        return self if self.rows_hook is None else self.rows_hook(self)

    @property
    def quantities(self) -> tuple[Quantity, ...]:
        """The built-in quantities bounded."""
        return tuple(c.quantity for c in self.constraints
                     if isinstance(c, QuantityConstraint))

    @property
    def path_constraints(self) -> tuple[PathConstraint, ...]:
        """The user and Cartesian constraints as given (not widened by :meth:`relaxed`):
        what a plan of this problem is verified against."""
        if self.given_constraints is not None:
            return self.given_constraints
        return tuple(c for c in self.constraints if isinstance(c, PathConstraint))

    @property
    def bound_rows(self) -> list[CanonicalConstraint]:
        """The rows of the bounds (without the boundary-state rows)."""
        return [c for c in self.canon if c.boundary is None]

    @property
    def s(self) -> np.ndarray:
        return self.path.phi(self.u)

    def relaxed(self, slack: float) -> "Transcription":
        """The same problem with every bound widened by ``slack`` times its half-width on
        each side (``bounds``, which the plan is verified against, unchanged)."""
        cons = []
        for c in self.constraints:
            lo, hi = np.asarray(c.bound.lower, float), np.asarray(c.bound.upper, float)
            d = slack * 0.5 * (hi - lo)
            cons.append(c.with_bound(Bound(lo - d, hi + d, c.bound.s_table)))
        return replace(self, constraints=cons, given_constraints=self.path_constraints,
                       canon=_canonical(self.robot, self.path, cons, self.u, self.start,
                                        self.end, self.pd))._hooked()

    def resample(self, extra_u: np.ndarray | None) -> "Transcription":
        """The same problem constrained also at ``extra_u`` (the dynamics projected afresh
        only there; points not the grid's own are kept as they are)."""
        if self.own_points:
            u = eval_points(self.grid, self.options, extra_u)
        else:
            u = self.u if extra_u is None else np.union1d(self.u, extra_u)
        pd = self._dynamics_at(u)
        return replace(self, u=u, pd=pd,
                       canon=_canonical(self.robot, self.path, self.constraints, u,
                                        self.start, self.end, pd))._hooked()

    def coarsened(self, options: PlanOptions) -> "Transcription":
        """The same problem on the uniform grid of ``options`` (the accuracy estimate's
        second grid, N / 2: its nodes and midpoints are nodes of this one), the dynamics
        reused at the points it shares with this one and projected afresh at the others (a
        coarse grid's own would take the 7-point stencil at every point: its spacing is above
        MAX_SAMPLED_SPACING)."""
        grid = Grid.uniform(options.intervals)
        u = eval_points(grid, options)
        pd = self._dynamics_at(u)
        return replace(self, options=options, grid=grid, u=u, pd=pd,
                       canon=_canonical(self.robot, self.path, self.constraints, u,
                                        self.start, self.end, pd))

    def _dynamics_at(self, u: np.ndarray) -> ProjectedDynamics | None:
        """The projected dynamics at the increasing points u: this transcription's where it
        has the point, computed afresh at the others (None when it keeps none: the rows
        of link quantities need none)."""
        if self.pd is None:
            return None
        old = np.searchsorted(self.u, u).clip(0, self.u.size - 1)
        have = self.u[old] == u
        if have.all():
            return take_dynamics(self.pd, None, old)
        new = _dynamics(self.robot, self.path, self.constraints, u[~have])
        # a kept point's index in self.pd, an added one's in new (after self.pd's)
        index = np.where(have, old, self.u.size + np.cumsum(~have) - 1)
        return take_dynamics(self.pd, new, index)

    @cached_property
    def _kappa(self) -> float:
        return _constant_guess(self.bound_rows, self.u)

    def kappa(self) -> float:
        """The largest constant b(u) with every bound satisfied (:func:`_constant_guess`)."""
        return self._kappa

    def time_scale(self) -> float:
        """The unit of b in which the solvers see the problem: kappa, so that the scaled
        b~ = b / kappa is of order one (1 when no constant b is feasible); or ``scale``
        where it is given (a seeded re-plan: its plan's unit, in which the plan's own
        motion has the same scaled values)."""
        if self.scale is not None:
            return self.scale
        k = self.kappa()
        return k if k > 0 else 1.0

    def _warm_guess(self, sdot: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """b~(u) of the motion a start state was sampled from (``PathState.origin``, path
        speed as a function of the coordinate of the path that plan was given; a
        :class:`SubPath` base maps this path's coordinate to it), fitted by the closest C^3
        quartic.  Near an end at rest phi' -> 0 and b~ = (s_dot / phi')^2 is 0 / 0: the
        last value where phi' is above 1e-5 of its largest is held there."""
        g = self.grid
        x = np.unique(np.concatenate([g.gauss(6)[0], g.u]))
        sig, f1 = self.path.phi(x), self.path.phi(x, 1)
        base = self.path.base
        s0, L = (float(base.s0), base.length) if isinstance(base, SubPath) else (0.0, 1.0)
        good = np.flatnonzero(f1 > 1e-5 * f1.max())
        y = (np.asarray(sdot(s0 + L * sig[good]), dtype=float) / L / f1[good]) ** 2
        # np.interp holds the end values beyond the last good point
        y = np.interp(np.arange(x.size), good, y)
        y = np.maximum(y, 1e-6 * float(np.max(y)))
        return _fit_quartic(g, x, y)

    def constant_guess(self) -> np.ndarray:
        """The feasible start: b(u) = 0.9 kappa, a = w = 0.  At an end in motion b(u) is
        blended over u in [0, BLEND] (a degree-7 Hermite polynomial) from the end's fixed
        (b~, a1, a2) to the constant, and fitted by the C^3 quartic closest to it; from a
        start sampled from a plan (``start.origin``), the rest of that plan's motion
        (:meth:`_warm_guess`)."""
        z = np.zeros(self.grid.n_z)
        k = self.kappa()
        base = 0.9 * k if k > 0 else 1e-6
        z[: self.grid.N + 1] = base
        if self.start.is_rest and self.end.is_rest:
            return z
        if self.start.origin is not None and not self.start.is_rest:
            return self._warm_guess(self.start.origin)
        g = self.grid
        x = np.unique(np.concatenate([g.gauss(6)[0], g.u]))
        y = np.full(x.size, base)
        nfix = fixed_count(self.path.order)
        for which, st in (("start", self.start), ("end", self.end)):
            if st.is_rest:
                continue
            b0, a1, a2 = retimed_state(self.path, which, st)
            d = [b0 - base, a1 if nfix >= 2 else 0.0, a2 if nfix >= 3 else 0.0, 0.0]
            v = x / BLEND if which == "start" else (1.0 - x) / BLEND
            sign = 1.0 if which == "start" else -1.0
            near = v < 1.0
            y[near] += _hermite(v[near], [d[j] * (sign * BLEND) ** j for j in range(4)],
                                [0.0] * 4)
        return _fit_quartic(g, x, np.maximum(y, 1e-3 * base))


def _fit_quartic(grid: Grid, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """z of the C^3 piecewise quartic on ``grid`` closest to the values y at x (least
    squares in the quartic B-spline basis)."""
    from scipy.interpolate import make_lsq_spline
    t = np.concatenate([[0.0] * 4, grid.u, [1.0] * 4])
    spl = make_lsq_spline(x, y, t, k=4)
    return np.concatenate([spl(grid.u)] + [spl.derivative(j)(grid.u) for j in (1, 2, 3)]
                          + [spl.derivative(4)(grid.midpoints())])


def scaled_constraints(canon: list[CanonicalConstraint], scale: float
                       ) -> list[CanonicalConstraint]:
    """The rows for the state b~ = b / scale (and a~ = a / scale): the coefficient of a
    monomial of degree d times scale^d, a velocity-level row's times sqrt(scale) more.
    Their values, and so the bounds, are unchanged."""
    if scale == 1.0:
        return canon
    f = np.array([float(scale) ** len(fac) for fac in FACTORS])
    out = []
    for c in canon:
        if isinstance(c.form, SpringForm):
            out.append(replace(c, form=c.form.time_scaled(f, float(np.sqrt(scale)))))
            continue
        C = c.form.coeffs * f * (np.sqrt(scale) if c.form.sqrt_b else 1.0)
        out.append(replace(c, form=replace(c.form, coeffs=C)))
    return out


def transcribe(robot: Robot, path: Path, bounds: Bounds, method: Method | str = Method.ED, *,
               extra: Iterable[Quantity | str] = (),
               options: PlanOptions | None = None, start: PathState | None = None,
               end: PathState | None = None,
               constraints: Iterable[PathConstraint] = (),
               check: bool = True, rows: bool = True) -> Transcription:
    """Validate the inputs (typed errors) and build the problem's :class:`Transcription`.
    ``rows`` False: the inputs validated alone, without the re-timing of an end in motion,
    the points, dynamics and rows (what a re-plan on its plan's own points,
    :func:`remainder_problem` with ``seed``, takes from it).

    ``start``/``end``: the boundary states in the coordinate of ``path`` (rest if None); an
    end in motion gets contact order 1 in the re-timing and its equality rows
    (:mod:`flextopp.transcription.boundary`).  ``check``: the path's checks (joint limits
    at 8 N + 1 points, regularity); off where the same path was checked on a grid at least
    twice as fine, whose points include these."""
    t0 = time.perf_counter()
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
    if check:   # (off for a coarser grid of a path already checked on a finer one)
        check_path(robot, path, opts.intervals, joint_limits=opts.check_joint_limits)
    bounds = bounds.validated(robot)
    try:
        extra_q = [Quantity(q) for q in extra]
    except ValueError as exc:
        raise InvalidInputError("extra", f"unknown quantity; known: "
                                f"{[q.value for q in Quantity]}", value=list(extra)) from exc
    path_cons = path_constraints(constraints, robot)
    if method is Method.BOUNDS and path_cons and not any(
            getattr(bounds, q.value, None) is not None for q in Quantity):
        own: tuple[Quantity, ...] = ()        # only the user's constraints
    else:
        own = method_quantities(method, bounds)
    quantities = tuple(dict.fromkeys(own + tuple(extra_q)))
    cons: list[AnyConstraint] = [*constraints_for(quantities, bounds, method), *path_cons]
    order = max(TIME_DERIVATIVE_ORDER[c.quantity] for c in cons)
    st = REST if start is None else _state(start, "start")
    en = REST if end is None else _state(end, "end")
    rpath = EndClusteredPath(path, order)
    grid = Grid.uniform(opts.intervals)
    if not rows:
        return Transcription(robot=robot, bounds=bounds, method=method, options=opts,
                             constraints=cons, path=rpath, grid=grid, u=np.zeros(0),
                             canon=[], deadline=t0 + opts.time_limit, start=st, end=en)
    if not (st.is_rest and en.is_rest):
        rpath = _moving_retiming(robot, rpath, cons, st, en)
    u = eval_points(grid, opts)
    pd = _dynamics(robot, rpath, cons, u)
    return Transcription(robot=robot, bounds=bounds, method=method, options=opts,
                         constraints=cons, path=rpath, grid=grid, u=u,
                         canon=_canonical(robot, rpath, cons, u, st, en, pd),
                         deadline=t0 + opts.time_limit, start=st, end=en, pd=pd)


def path_constraints(constraints: Iterable[PathConstraint], robot: Robot
                      ) -> list[PathConstraint]:
    """The user and Cartesian constraints, each checked against the robot (typed errors
    before any solving)."""
    if isinstance(constraints, PathConstraint):
        constraints = [constraints]
    out: list[PathConstraint] = []
    for c in constraints:
        if not isinstance(c, PathConstraint):
            raise InvalidInputError("constraints", "expected flextopp Constraint objects "
                                    "(ft.Constraint.second_order, .cartesian_speed, ...)",
                                    value=type(c).__name__)
        out.append(c.validated(robot, [o.name for o in out]))
    return out


#: old nodes closer than this (in u) to the start of a remainder are dropped (the first
#: interval would be degenerate; the old motion is then C^3 across it to round-off)
REMAINDER_MIN_H = 1e-9


def remainder_problem(tr: Transcription, stride: int = 1, seed: Transcription | None = None
                      ) -> tuple[Transcription, np.ndarray, np.ndarray] | None:
    """The re-plan ``tr`` (a start in motion sampled from a plan, ``tr.start.origin`` a
    :class:`~flextopp.transcription.boundary.SampledMotion`) transcribed on the remainder of
    that plan instead: the re-timing :class:`~flextopp.path.states.RemainderRetiming` and a
    grid whose nodes are the old plan's nodes after the state (and the state's point), so that the old motion is a
    point of this problem (returned as the second element, z).  ``stride`` = 2 keeps every
    second of those nodes (the coarse grid of the accuracy estimate; z is then only the old
    motion's node states, not a C^3 quartic on that grid).  ``seed``: the transcription the
    old plan was solved on, whose points (after the state) and dynamics the remainder takes
    over (:func:`_on_old_points`; the third element maps each point to its index there, -1
    for a new one: a warm start carries that plan's multipliers by it).  None when the
    state is not sampled from a plan, or that plan does not end where ``tr`` does."""
    motion = tr.start.origin
    if not isinstance(motion, SampledMotion) or tr.start.is_rest or not tr.end.is_rest:
        return None
    base = tr.path.base
    s0 = float(base.s0) if isinstance(base, SubPath) else 0.0
    if motion.span[1] != 1.0 or (isinstance(base, SubPath) and base.s1 != 1.0) \
            or motion.path.order != tr.path.order or not motion.span[0] <= s0 < 1.0 \
            or motion.path.end_speed != 0.0:
        # (a plan that ended in motion: its remainder would end so too, and a rest end
        # has no rows of its own to stop it)
        return None
    x_t = motion.remainder_start(s0)
    old = motion.b
    uo = old.grid.u
    keep = np.flatnonzero((1.0 - uo) < x_t - REMAINDER_MIN_H)        # nodes after u_t
    if keep.size == 0 or keep[-1] != uo.size - 1:
        return None
    if stride > 1:
        keep = keep[::-1][::stride][::-1]                   # every stride-th, the end kept
    if seed is not None and keep.size > 2 and \
            uo[keep[0]] - (1.0 - x_t) < SLIVER * (uo[keep[1]] - uo[keep[0]]):
        # a sliver of an interval before the first old node: that node is dropped (the old
        # motion is then fitted there; a first interval of 3e-5 against 2e-2 made the
        # warm-started Newton matrix need shifts of 1e14)
        keep = keep[1:]
        merged = True
    else:
        merged = False
    u_nodes = np.concatenate([[1.0 - x_t], uo[keep]])
    v = np.concatenate([[0.0], 1.0 - (1.0 - uo[keep]) / x_t])
    v[-1] = 1.0
    if np.any(np.diff(v) <= 0):
        return None
    grid = Grid(v)
    # the old motion in v: b_v = b_u / x_t^2, its k-th v-derivative x_t^(k-2) b_u^(k)
    st = old.states(u_nodes)
    N = grid.N
    z = np.zeros(grid.n_z)
    for k in range(4):
        z[k * (N + 1):(k + 1) * (N + 1)] = st[k] * x_t ** (k - 2)
    j, _ = old.grid.locate(0.5 * (u_nodes[:-1] + u_nodes[1:]))
    z[4 * (N + 1):] = old.z[4 * (old.grid.N + 1):][j] * x_t ** 2
    if merged:
        # (the old motion is no C^3 quartic on the merged first interval: the closest one,
        # at 8 points an interval, so that z is a point of this problem as the solver sees it)
        xg = grid.gauss(8)[0]
        coef = fit_spline(grid.u, xg, old.states(1.0 - x_t * (1.0 - xg))[0] / x_t ** 2)
        z = quartic_basis(grid) @ coef
    path = RemainderRetiming(base, motion.path, x_t)
    if seed is not None:
        on = _on_old_points(tr, seed, path, grid, x_t)
        if on is None:
            return None
        u, pd, point_of = on
    else:
        u = eval_points(grid, tr.options)
        pd = _dynamics(tr.robot, path, tr.constraints, u)  # (tr.pd is of tr's path and u)
        point_of = np.full(u.size, -1)
    canon = _canonical(tr.robot, path, tr.constraints, u, tr.start, tr.end, pd)
    out = replace(tr, path=path, grid=grid, u=u, canon=canon, pd=pd)
    if seed is not None:
        out = replace(out, own_points=False,
                      rows_hook=lambda t: seeded_start_rows(t, z))._hooked()
    return out, z, point_of


def seeded_start_rows(tr: Transcription, z: np.ndarray) -> Transcription:
    """``tr`` (a re-plan on its plan's own points, a start in motion) with the bound rows at
    the points of its first interval (the state's among them; the old plan had no point at
    the state, and a first interval merged with a sliver before it is the old motion's
    fit ``z``) relaxed to what the old plan held there: at the state's point the
    rows the fixed states (b~, a1, a2 up to the order the boundary rows fix) determine are
    freed (constants, which next to the boundary rows fixing the same states make the
    constraints at that point dependent: a velocity bound active at the state, say); the
    others widened to the old motion ``z``'s value where it lies outside, by at most the
    dense tolerance (the old plan held its bounds at its points and to that tolerance
    between them: its continuation, the only one from a state on an active bound, meets
    them there only so).  The re-plan is verified densely against the bounds themselves,
    its first interval included."""
    if tr.start.is_rest:
        return tr
    # (the old points of the first interval too: where a sliver was merged into it, z is
    # the old motion's fit there, not the motion itself)
    new = tr.u < tr.grid.u[1]
    k = fixed_count(tr.path.order)
    determined = np.array([all(i < k for i in f) for f in FACTORS])
    tol = tr.options.dense_tolerance
    st = PiecewiseQuartic(tr.grid, z).states(tr.u[new])
    mono = np.stack([np.prod([st[i] for i in f], axis=0) if f else np.ones(st[0].shape)
                     for f in FACTORS], axis=1)                          # (points, 11)
    root = np.sqrt(np.maximum(st[0], 0.0))
    out = []
    for c in tr.canon:
        if c.boundary is not None or not isinstance(c.form, LinearForm):
            out.append(c)
            continue
        lo, hi = c.lower.copy(), c.upper.copy()
        with np.errstate(invalid="ignore"):
            half = np.where(np.isfinite(hi[new] - lo[new]), 0.5 * (hi[new] - lo[new]),
                            np.maximum(1.0, np.abs(np.where(np.isfinite(lo[new]), lo[new],
                                                            hi[new]))))
        val = np.einsum("eik,ek->ei", c.form.coeffs[new], mono)
        if c.form.sqrt_b:
            val = val * root[:, None]
        with np.errstate(invalid="ignore"):
            lo[new] = np.where(np.isfinite(lo[new]),
                               np.minimum(lo[new], np.maximum(val, lo[new] - tol * half)),
                               lo[new])
            hi[new] = np.where(np.isfinite(hi[new]),
                               np.maximum(hi[new], np.minimum(val, hi[new] + tol * half)),
                               hi[new])
        free = np.all(c.form.coeffs[0][:, ~determined] == 0.0, axis=1)
        lo[0] = np.where(free, -np.inf, lo[0])
        hi[0] = np.where(free, np.inf, hi[0])
        out.append(replace(c, lower=lo, upper=hi))
    return replace(tr, canon=out)


def _on_old_points(tr: Transcription, seed: Transcription, path: RemainderRetiming,
                   grid: Grid, x_t: float
                   ) -> tuple[np.ndarray, ProjectedDynamics | None, np.ndarray] | None:
    """The remainder's constraint points and dynamics on the points of the transcription
    ``seed`` the old plan was solved on (its refinement's too): those after u_t mapped to
    v = 1 - (1 - u) / x_t with their dynamics rescaled (no projection afresh), and the new
    grid's own points in its first interval (the state's point v = 0 among them) projected
    afresh; with each point's index in ``seed`` (-1: a new point).  None when the seed's
    dynamics cannot be rescaled or the points do not increase."""
    u_t = 1.0 - x_t
    idx = np.flatnonzero(seed.u > u_t + REMAINDER_MIN_H)
    v_old = 1.0 - (1.0 - seed.u[idx]) / x_t
    v_old[seed.u[idx] == 1.0] = 1.0
    first = eval_points(grid, tr.options)
    first = first[(first < grid.u[1]) & ~np.isin(first, v_old)]
    u = np.concatenate([first, v_old])
    order = np.argsort(u, kind="stable")
    u = u[order]
    if np.any(np.diff(u) <= 0) or u[0] != 0.0:
        return None
    point_of = np.concatenate([np.full(first.size, -1), idx])[order]
    if seed.pd is None:
        return u, None, point_of
    old_pd = take_dynamics(seed.pd, None, idx)
    scaled = rescaled_dynamics(old_pd, x_t, v_old)
    if scaled is None:
        return None
    new = _dynamics(tr.robot, path, tr.constraints, first)
    # (first's points are indexed 0.. in new, the old ones after them)
    index = np.concatenate([np.arange(first.size), first.size + np.arange(idx.size)])[order]
    return u, take_dynamics(new, scaled, index), point_of


#: a re-plan on the old plan's points (``remainder_problem(seed=...)``) merges a first
#: interval shorter than this fraction of the next one into it
SLIVER = 0.25


#: grid of the fallback estimate of u' at the ends (:func:`_moving_retiming`)
SPEED_GRID = 32


#: interior points where the re-timing of an end in motion must have phi' > 0
MONOTONE_POINTS = 2001


def _moving_retiming(robot: Robot, rest: EndClusteredPath, cons: list[AnyConstraint],
                     start: PathState, end: PathState) -> EndClusteredPath:
    """The re-timing (:class:`EndClusteredPath`) for ends in motion.

    A rest-to-rest plan starts with u' = c, c^2 the largest b~ the rows at the end point of
    the rest re-timing allow (its p-th derivative rows are active there: kappa at that one
    point).  An end in motion gets the polynomial P0 of phi' = (phi_r' + (1 - phi_r) P0(u) +
    phi_r P1(1 - u)) / Z that makes the state's motion phi(c t): phi'(0) = s_dot / c,
    phi''(0) = s_ddot / c^2, phi'''(0) = s_dddot / c^3 (as many as the state fixes), i.e.
    P0 = Z (s_dot / c, s_ddot / c^2, s_dddot / (2 c^3)); at u = 1 the same with 1 - u (the sign
    of the odd terms flips).  Then b~ = c^2 and a1 = a2 = 0 at that end: no layer to resolve,
    whatever s_ddot and s_dddot.  Z = 1 / (1 - sum g_k I_k), I_k = int (1 - phi_r) u^k du.
    phi'(end) < 2 at any P: for fast states c is first raised until the speed targets
    s_dot / c sum to 1.8 at most.  A braking state can make phi' vanish inside (0, 1): c is
    then raised by factors of 1.25 at the ends in motion until phi' > 0 at MONOTONE_POINTS
    interior points (b~ there is then above the rest value)."""
    from math import factorial
    from numpy.polynomial import Polynomial as P
    p = rest.order
    ends = _canonical(robot, rest, cons, np.array([0.0, 1.0]))
    cs = []
    for e in (0, 1):
        rows = [replace(c, form=(c.form.points(slice(e, e + 1))
                                 if isinstance(c.form, SpringForm)
                                 else replace(c.form, coeffs=c.form.coeffs[e:e + 1])),
                        lower=c.lower[e:e + 1], upper=c.upper[e:e + 1]) for c in ends]
        k = _constant_guess(rows, np.array([float(e)]))
        if not 0 < k < KAPPA_MAX:            # the end point alone does not bound b~
            u = Grid.uniform(SPEED_GRID).u
            k = _constant_guess(_canonical(robot, rest, cons, u), u)
        cs.append(float(np.sqrt(k)) if 0 < k < KAPPA_MAX else 1.0)
    nfix = fixed_count(p)
    dr = P([0.0, 1.0]) ** (p - 1) * P([1.0, -1.0]) ** (p - 1)
    phi_r = dr.integ()
    phi_r = phi_r / phi_r(1.0)
    I = np.array([((1.0 - phi_r) * P([0.0, 1.0]) ** j).integ()(1.0) for j in range(nfix)])
    u_in = np.linspace(0.0, 1.0, MONOTONE_POINTS + 2)[1:-1]
    sign = np.array([1.0, -1.0, 1.0])[:nfix]
    # phi'(end) = P(0) / Z < 2 at any lambda: the speed targets s_dot / c must sum below 2
    tsum = sum(st.s_dot / c for st, c in zip((start, end), cs))
    if tsum > 1.8:
        cs = [c * tsum / 1.8 for c in cs]
    best = None
    for _ in range(100):
        g = []
        for st, c, sg in ((start, cs[0], 1.0), (end, cs[1], -1.0)):
            if st.is_rest:
                g.append(np.zeros(nfix))
                continue
            d = np.array(st.derivatives()[:nfix])
            scale = np.array([c ** (j + 1) * factorial(j) for j in range(nfix)])
            g.append(d / scale * (sign if sg < 0 else 1.0))
        denom = 1.0 - float((g[0] + g[1]) @ I)
        if denom > 0.1 - 1e-9:
            Z = 1.0 / denom
            cand = EndClusteredPath(rest.base, p, start_poly=tuple(Z * g[0]),
                                    end_poly=tuple(Z * g[1]))
            if np.all(cand.phi(u_in, 1) > 0):
                return cand
            best = cand
        cs = [c * (1.0 if st.is_rest else 1.25) for c, st in zip(cs, (start, end))]
    assert best is not None                 # pragma: no cover - c large gives phi_r'
    return best


def _state(state: object, field: str) -> PathState:
    if not isinstance(state, PathState):
        raise InvalidInputError(field, "expected a flextopp PathState (s_dot, s_ddot, "
                                "s_dddot)", value=type(state).__name__)
    return replace(state.validated(field), s=None)

