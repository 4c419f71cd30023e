"""Dense verification, independent of the solver: every bounded quantity recomputed from the
continuous b(u) and fresh path-projected dynamics on a dense resampling."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .core.constraints import Bounds, motor_columns
from .core.quantities import Quantity
from .errors import InvalidInputError
from .model.robot import Robot
from .path import EndClusteredPath
from .result import PEAK_TOLERANCE, Plan, Verification
from .core.dynamics import (ProjectedDynamics, path_jet, project_dynamics,
                            project_dynamics_sampled, rescaled_dynamics, take_dynamics)
from .core.elastic import SpringForm, evaluate_any, signal_form
from .core.quantities import LinearForm, needs_dynamics
from .core.path_constraints import Constraint as PathConstraint
from .transcription.quartic import Grid, PiecewiseQuartic

__all__ = ["normalised", "resample_dense", "Resampling", "dense_sampling", "DenseSampling",
           "verify_plan", "PEAK_TOLERANCE", "REPORTED",
           "ACTIVE"]

#: the quantities reported in ``peaks`` (as in the paper's Table I), in this order
REPORTED = (Quantity.LINK_VELOCITY, Quantity.LINK_ACCELERATION, Quantity.LINK_JERK,
            Quantity.LINK_SNAP, Quantity.MOTOR_ANGLE, Quantity.MOTOR_VELOCITY,
            Quantity.MOTOR_TORQUE, Quantity.ELASTIC_DEFLECTION, Quantity.ELASTIC_TORQUE)


#: a bound counts as active where |x|/bound >= ACTIVE
ACTIVE = 0.995

#: the dense check's projected dynamics: a 3-point stencil, ~1e-6 relative (the contract's
#: default tolerance is PEAK_TOLERANCE = 1e-3, the smallest accepted 1e-5) at less than
#: half the cost of the 7-point one
CHECK_STENCIL = 3


def _ranges(s: np.ndarray, mask: np.ndarray, gap: float = 0.01) -> list[tuple[float, float]]:
    """Runs of ``mask`` as (s_start, s_end) pairs; runs closer than ``gap`` in s merge."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero((np.diff(idx) > 1) & (np.diff(s[idx]) > gap))
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return [(float(s[a]), float(s[b])) for a, b in zip(starts, ends)]


def normalised(value: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """|x| / bound generalised to asymmetric bounds: (x - mid) / half-width, so that
    <= 1 means within bounds; for symmetric bounds it is |x| / upper.  0 where there is no
    bound on either side (a row the presolve found implied, transcription/presolve.py)."""
    free = ~np.isfinite(lower) & ~np.isfinite(upper)
    if np.any(free):
        lower, upper = np.where(free, -1.0, lower), np.where(free, 1.0, upper)
        return np.where(free, 0.0, np.abs(value - 0.5 * (lower + upper))
                        / (0.5 * (upper - lower)))
    mid = 0.5 * (lower + upper)
    half = 0.5 * (upper - lower)
    return np.abs(value - mid) / half


#: dense resampling: DENSE_POINTS equally spaced points per grid interval, where the
#: projected dynamics come from differences of the neighbouring points
#: (:func:`flextopp.core.dynamics.project_dynamics_sampled`); then, at every sampled local
#: maximum of a bounded quantity above NEAR (the end samples included), the vertex of the
#: parabola through it and its two neighbours, evaluated afresh where the parabola rises
#: more than PEAK_GAIN above the sampled maximum.  A smooth peak between two points is then
#: found to O(delta^3) (a sampled maximum alone misses it by up to delta^2 |f''| / 8), and
#: the peaks at the kinks of the C^3 quartic (its nodes) are sample points.
DENSE_POINTS = 6
#: the first and last END_INTERVALS intervals, where a motion from rest changes fastest in
#: the re-timed coordinate (the transcription samples them finely too), get END_POINTS
END_INTERVALS, END_POINTS = 5, 24
NEAR = 0.98
PEAK_GAIN = 1e-5
#: a reported (not constrained) quantity's peaks are located only where a sampled local
#: maximum is within this share of its largest sample: the peak reported is the largest,
#: and a parabola's vertex rises above its sample by ~delta^2 |f''| / 8, far below 1 %
#: (a quantity not constrained may exceed its bound everywhere, e.g. R's motor torque:
#: locating every local maximum above NEAR was half the points located)
TOP_SHARE = 0.01


def _vertices(u: np.ndarray, r: np.ndarray, top_only: bool = False) -> np.ndarray:
    """Vertices of the parabolas through each sampled local maximum of the columns of ``r``
    (points x columns) above NEAR and its two neighbours, or it and two neighbours on one
    side (at an end sample: the first or last three samples), where the vertex lies within a
    sample of the maximum and the parabola's peak exceeds the sampled value by more than
    PEAK_GAIN.  ``top_only``: only the local maxima within TOP_SHARE of their column's
    largest sample (a reported quantity's peak, not every local maximum above its bound)."""
    n = u.size
    if n < 3:
        return np.empty(0)
    f0, f1, f2 = r[:-2], r[1:-1], r[2:]
    h0, h1 = np.diff(u)[:-1, None], np.diff(u)[1:, None]
    # the parabola about each interior sample c: f_c + g (x - u_c) + curv (x - u_c)^2
    d0, d1 = (f1 - f0) / h0, (f2 - f1) / h1
    curv = (d1 - d0) / (h0 + h1)                                # < 0 at a strict maximum
    g = d0 + curv * h0
    peak = np.zeros(r.shape, dtype=bool)
    peak[1:-1] = (f1 >= f0) & (f1 >= f2)
    peak[0], peak[-1] = r[0] >= r[1], r[-1] >= r[-2]
    peak &= r > NEAR
    if top_only:
        peak &= r >= (1.0 - TOP_SHARE) * r.max(axis=0, initial=-np.inf)[None, :]
    i, col = np.nonzero(peak)
    lo, hi = u[np.maximum(i - 1, 0)], u[np.minimum(i + 1, n - 1)]
    found = []
    # the parabola centred on the maximum, and the two one-sided ones (through it and two
    # samples on one side): at a node of the quartic, where a3 has a kink, the maximum of a
    # quantity may lie beside the node, which only the one-sided parabola sees
    for shift in (0, -1, 1):
        c = np.clip(i + shift, 1, n - 2) - 1                    # row of the parabola
        cv, gv = curv[c, col], g[c, col]
        ok = cv < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            x = u[c + 1] - gv / (2 * cv)
            top = r[c + 1, col] - gv * gv / (4 * cv)
        ok &= (x >= lo) & (x <= hi) & (top > r[i, col] + PEAK_GAIN)
        found.append(x[ok])
    return np.unique(np.concatenate(found))


def _sampling(g: Grid) -> np.ndarray:
    """DENSE_POINTS equally spaced points per interval, END_POINTS in the END_INTERVALS
    first and last ones."""
    K = min(END_INTERVALS, g.N // 4)
    h = g.h
    parts = []
    for a, b, m in ((0, K, END_POINTS), (K, g.N - K, DENSE_POINTS), (g.N - K, g.N, END_POINTS)):
        t = np.arange(m) / m
        parts.append((g.u[a:b, None] + h[a:b, None] * t[None, :]).ravel())
    return np.append(np.concatenate(parts), g.u[-1])


def _bounded(bounds: Bounds, constrained: tuple[Quantity, ...]) -> list[Quantity]:
    return [q for q in dict.fromkeys(REPORTED + (Quantity.RIGID_TORQUE,) + constrained)
            if bounds.get(q) is not None]


@dataclass(frozen=True)
class DenseSampling:
    """What :func:`resample_dense` needs at the points of :func:`_sampling` that does not
    depend on b(u): the points, the canonical form of every bounded quantity there (from
    fresh projected dynamics) and the bounds, side by side (columns quantity-major,
    joint-minor: one normalisation for all quantities), with the column layout.  It depends
    on the grid, the robot, the re-timed path, the bounds and the constrained quantities
    alone, so the resamplings of several b(u) on one grid (a refinement's solutions, the
    final verification) share it."""

    u: np.ndarray
    bounded: tuple[Quantity, ...]
    forms: tuple[LinearForm | SpringForm, ...]
    #: the name of each form: the bounded quantities', then the user constraints'
    keys: tuple[str, ...]
    extra: tuple[PathConstraint, ...]
    lower: np.ndarray           #: (points, columns): the bounds side by side
    upper: np.ndarray
    edges: np.ndarray           #: quantity k's columns are edges[k]:edges[k + 1]
    constrained: np.ndarray     #: (columns,): the column's quantity is constrained
    #: the projected dynamics (or the path's jet) at ``u``: a re-plan on the remainder of
    #: this grid takes them over (:func:`dense_sampling`'s ``reuse``)
    pd: ProjectedDynamics | None = field(default=None, repr=False, compare=False)


def _side_by_side(arrays: list[np.ndarray], n: int) -> np.ndarray:
    """Arrays of shape (n, k_i) side by side, (n, sum k_i)."""
    return np.concatenate(arrays, axis=1) if arrays else np.zeros((n, 0))


def _columns(bounded: tuple[Quantity, ...], robot: Robot, bounds: Bounds, pd: ProjectedDynamics,
             s: np.ndarray, b: PiecewiseQuartic | None = None,
             extra: tuple[PathConstraint, ...] = ()
             ) -> tuple[tuple[LinearForm | SpringForm, ...], np.ndarray | None, np.ndarray, np.ndarray]:
    """At the points of ``pd`` (``s``: their path coordinate): the forms of ``bounded`` and
    of the user constraints ``extra`` (each from its own definition at these points), their
    values side by side for the motion ``b`` (None without it), and the bounds side by
    side."""
    n = pd.s.size
    forms = (tuple(signal_form(q, pd, robot) for q in bounded)
             + tuple(c.coefficients(robot, pd) for c in extra))
    vals = None if b is None else _side_by_side(evaluate_any(forms, *b.states(pd.s)), n)
    limits = ([motor_columns(robot, q, *_limits(bounds, q, s)) for q in bounded]
              + [c.limits(s) for c in extra])
    return (forms, vals, _side_by_side([lo for lo, _ in limits], n),
            _side_by_side([hi for _, hi in limits], n))


#: a point of a remainder's dense sampling is one of its plan's when the two coordinates
#: agree to this (the map v -> u is one multiplication and two subtractions in [0, 1])
SAME_POINT = 1e-12


def _reused_dynamics(robot: Robot, path: EndClusteredPath, v: np.ndarray,
                     old: DenseSampling, x_t: float) -> ProjectedDynamics | None:
    """The dynamics at the dense points ``v`` of a remainder (u = 1 - x_t (1 - v) in the
    coordinate of the plan whose dense sampling is ``old``): at the points after the last
    one that is not among old's, old's dynamics rescaled
    (:func:`~flextopp.core.dynamics.rescaled_dynamics`); before it, and at two more points
    (so that the differences of the fresh part see no edge of the old one), projected
    afresh.  None when old has no dynamics to take over (a preset's coordinate)."""
    if old.pd is None or old.pd.coord is not None or np.isnan(old.pd.m).any():
        return None           # (no dynamics: the old plan's bounds were all kinematic)
    u = 1.0 - x_t * (1.0 - v)
    j = np.clip(np.searchsorted(old.u, u), 1, old.u.size - 1)
    near = np.where(np.abs(old.u[j - 1] - u) < np.abs(old.u[j] - u), j - 1, j)
    match = np.abs(old.u[near] - u) <= SAME_POINT
    miss = np.flatnonzero(~match)
    cut = 0 if miss.size == 0 else min(int(miss[-1]) + 3, v.size)
    if cut == v.size:
        return None
    scaled = rescaled_dynamics(take_dynamics(old.pd, None, near[cut:]), x_t, v[cut:])
    if scaled is None:
        return None
    if cut == 0:
        return scaled
    fresh = project_dynamics_sampled(robot, path, v[:cut])
    return take_dynamics(fresh, scaled, np.arange(v.size))


def dense_sampling(grid: Grid, robot: Robot, path: EndClusteredPath, bounds: Bounds,
                   constrained: tuple[Quantity, ...],
                   extra: tuple[PathConstraint, ...] = (),
                   reuse: tuple[DenseSampling, float] | None = None) -> DenseSampling:
    """The :class:`DenseSampling` of ``grid``: only the bounded quantities (all that a
    verification reports) and the user constraints ``extra`` (all constrained); a plan
    whose bounds are all kinematic needs no dynamics.  ``reuse``: the dense sampling of
    the plan whose remainder this grid is, and x_t (a seeded re-plan): its dynamics are
    taken over where the points are its own (:func:`_reused_dynamics`)."""
    bounded = tuple(_bounded(bounds, constrained))
    u = _sampling(grid)
    dyn = needs_dynamics(bounded)
    pd = None if reuse is None or not dyn else _reused_dynamics(robot, path, u, *reuse)
    if pd is None:
        pd = project_dynamics_sampled(robot, path, u) if dyn else path_jet(robot, path, u)
    forms, _, lower, upper = _columns(bounded, robot, bounds, pd, path.phi(u), None, extra)
    widths = [f.width for f in forms]
    keys = tuple(q.value for q in bounded) + tuple(c.name for c in extra)
    on = [q in constrained for q in bounded] + [True] * len(extra)
    con = (np.concatenate([np.full(w, c) for c, w in zip(on, widths)])
           if widths else np.zeros(0, dtype=bool))
    return DenseSampling(u=u, bounded=bounded, forms=forms, keys=keys, extra=tuple(extra),
                         lower=lower, upper=upper,
                         edges=np.concatenate([[0], np.cumsum(widths)]).astype(int),
                         constrained=con, pd=pd)


def _limits(bounds: Bounds, q: Quantity, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    bound = bounds.get(q)
    assert bound is not None
    return bound.at(s)


@dataclass(frozen=True)
class Resampling:
    """A dense resampling of one b(u) (:func:`resample_dense`): the points u, every bounded
    signal there, per point the worst normalised constrained value, and every bounded
    quantity normalised by its bound."""

    u: np.ndarray
    vals: dict[str, np.ndarray]
    worst: np.ndarray
    norm: dict[str, np.ndarray]
    #: the points that steer the refinement first: the samples and the constrained
    #: quantities' vertices (not those located for a reported quantity alone)
    steers: np.ndarray


def resample_dense(b: PiecewiseQuartic, robot: Robot, path: EndClusteredPath,
                   bounds: Bounds, constrained: tuple[Quantity, ...],
                   sampling: DenseSampling | None = None,
                   extra: tuple[PathConstraint, ...] = ()) -> Resampling:
    """Points u, every signal there, and per point the largest normalised value of the
    constrained quantities: :func:`_sampling`, plus the peaks between its points
    (:func:`_vertices`), every signal recomputed from fresh projected dynamics.
    ``sampling``: :func:`dense_sampling` of this grid, robot, path and bounds, when
    already computed."""
    if sampling is None:
        sampling = dense_sampling(b.grid, robot, path, bounds, constrained, extra)
    bounded, con, edges = sampling.bounded, sampling.constrained, sampling.edges
    keys = sampling.keys

    def worst_of(r: np.ndarray) -> np.ndarray:
        """Per point the largest normalised value of the constrained columns."""
        return r[:, con].max(axis=1) if con.any() else np.zeros(r.shape[0])

    u = sampling.u
    vals = _side_by_side(evaluate_any(sampling.forms, *b.states(u)), u.size)
    cols = normalised(vals, sampling.lower, sampling.upper)
    worst = worst_of(cols)
    # the peaks of every constrained quantity are located, and of a reported one its
    # largest (TOP_SHARE); at each located point the constrained quantities are measured
    # too: the verdict reads them all (a reported quantity's peak may fall where a
    # constrained one is higher than at its own located vertex).  The refinement's points are the samples and the constrained vertices (a
    # reported quantity that is not time-scale covariant, e.g. the motor torque under IC,
    # would otherwise steer it), see Resampling.steers
    checked = _vertices(u, cols[:, con])
    new = np.setdiff1d(np.union1d(checked, _vertices(u, cols[:, ~con], top_only=True)), u)
    steers = np.ones(u.size, dtype=bool)
    if new.size:
        pd = (project_dynamics(robot, path, new, stencil=CHECK_STENCIL)
              if needs_dynamics(bounded) else path_jet(robot, path, new))
        _, vals_new, lo_new, hi_new = _columns(bounded, robot, bounds, pd, path.phi(new), b,
                                               sampling.extra)
        assert vals_new is not None
        cols_new = normalised(vals_new, lo_new, hi_new)
        worst_new = worst_of(cols_new)
        steers = np.concatenate([steers, np.isin(new, checked)])
        order = np.argsort(np.concatenate([u, new]), kind="stable")
        u = np.concatenate([u, new])[order]
        vals = np.concatenate([vals, vals_new])[order]
        cols = np.concatenate([cols, cols_new])[order]
        worst = np.concatenate([worst, worst_new])[order]
        steers = steers[order]
    out = {k: vals[:, a:e] for k, a, e in zip(keys, edges[:-1], edges[1:])}
    norm = {k: cols[:, a:e] for k, a, e in zip(keys, edges[:-1], edges[1:])}
    return Resampling(u, out, worst, norm, steers)


def verify_plan(plan: Plan, resampled: Resampling | None = None) -> Verification:
    """Recompute every bounded quantity on a dense resampling (:func:`resample_dense`:
    fresh path-projected dynamics and the continuous b(u), not the solver's variables);
    report peak normalised values per quantity and joint.  ``resampled`` passes a
    resampling already computed for this plan's b."""
    if plan.b is None:
        raise InvalidInputError("plan", f"plan has no trajectory (status "
                                f"{plan.status.value})")
    if resampled is None:
        resampled = resample_dense(plan.b, plan.robot, plan.path, plan.bounds,
                                   plan.constrained, extra=tuple(plan.constraints))
    u = resampled.u
    # the bounds are read on the part planned; where and when active is reported in s of
    # the path given to plan() (a re-plan covers its part span = [s0, s1])
    s = plan.span[0] + (plan.span[1] - plan.span[0]) * plan.path.phi(u)
    peaks, where, when, active = {}, {}, {}, {}
    at = {key: np.argmax(r, axis=0) for key, r in resampled.norm.items()}
    # the time of every peak, one evaluation of t(u) for all of them
    t_all = plan.b.time(u[np.concatenate(list(at.values()))]) if at else np.zeros(0)
    edges = np.cumsum([0] + [a.size for a in at.values()])
    for k, (key, r) in enumerate(resampled.norm.items()):   # every bounded quantity
        peaks[key] = r.max(axis=0)
        where[key] = s[at[key]]
        when[key] = t_all[edges[k]:edges[k + 1]]
        active[key] = [_ranges(s, r[:, i] >= ACTIVE) for i in range(r.shape[1])]
    return Verification(peaks=peaks, where_s=where, where_t=when,
                        constrained=tuple(q.value for q in plan.constrained
                                          if q.value in peaks)
                        + tuple(c.name for c in plan.constraints), points=u.size,
                        active=active, tolerance=plan.dense_tolerance)
