"""Dense verification, independent of the solver: every bounded quantity recomputed from the
continuous b(u) and fresh path-projected dynamics on a dense resampling."""

from __future__ import annotations

import numpy as np

from .core.constraints import Bounds
from .core.quantities import Quantity
from .model.robot import Robot
from .path import EndClusteredPath
from .result import PEAK_TOLERANCE, Plan, Verification
from .core.dynamics import project_dynamics_sampled
from .core.quantities import evaluate_signals
from .trajectory import signals_at
from .transcription.quartic import PiecewiseQuartic

__all__ = ["normalised", "dense_resampling", "verify_plan", "PEAK_TOLERANCE", "REPORTED",
           "ACTIVE"]

#: the quantities reported in ``peaks`` (as in the paper's Table I), in this order
REPORTED = (Quantity.LINK_VELOCITY, Quantity.LINK_ACCELERATION, Quantity.LINK_JERK,
            Quantity.LINK_SNAP, Quantity.MOTOR_ANGLE, Quantity.MOTOR_VELOCITY,
            Quantity.MOTOR_TORQUE, Quantity.ELASTIC_DEFLECTION, Quantity.ELASTIC_TORQUE)


#: a bound counts as active where |x|/bound >= ACTIVE
ACTIVE = 0.995

#: the dense check's projected dynamics: a 3-point stencil, ~1e-6 relative (its tolerance
#: is PEAK_TOLERANCE = 5e-3) at less than half the cost of the 7-point one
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
    <= 1 means within bounds; for symmetric bounds it is |x| / upper."""
    mid = 0.5 * (lower + upper)
    half = 0.5 * (upper - lower)
    return np.abs(value - mid) / half


#: dense resampling: DENSE_POINTS equally spaced points per grid interval, where the
#: projected dynamics come from differences of the neighbouring points
#: (:func:`flextopp.core.dynamics.project_dynamics_sampled`); then, at every sampled local
#: maximum of a bounded quantity above NEAR, the vertex of the parabola through it and its
#: two neighbours, evaluated afresh where the parabola rises more than PEAK_GAIN above the
#: sampled maximum.  A smooth peak between two points is then found to O(delta^3) (a
#: sampled maximum alone misses it by up to delta^2 |f''| / 8), and the peaks at the kinks
#: of the C^3 quartic (its nodes) are sample points.
DENSE_POINTS = 8
NEAR = 0.98
PEAK_GAIN = 1e-5


def _vertices(u: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Vertices of the parabolas through the sampled local maxima of the columns of ``r``
    (points x columns) above NEAR and their neighbours, where the parabola's peak exceeds
    the sampled value by more than PEAK_GAIN."""
    if u.size < 3:
        return np.empty(0)
    f0, f1, f2 = r[:-2], r[1:-1], r[2:]
    h0, h1 = np.diff(u)[:-1, None], np.diff(u)[1:, None]
    peak = (f1 >= f0) & (f1 >= f2) & (f1 > NEAR)
    # divided differences of the parabola through (u_{i-1}, u_i, u_{i+1})
    d0, d1 = (f1 - f0) / h0, (f2 - f1) / h1
    curv = (d1 - d0) / (h0 + h1)                                # < 0 at a strict maximum
    ok = peak & (curv < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        # f(x) = f1 + g (x - u_i) + curv (x - u_i)^2 with g the slope at u_i
        g = d0 + curv * h0
        x = -g / (2 * curv)
        gain = -g * g / (4 * curv)
    ok &= gain > PEAK_GAIN
    mid = np.broadcast_to(u[1:-1, None], r[1:-1].shape)
    return np.unique(np.clip(mid[ok] + x[ok], u[0], u[-1]))


def dense_resampling(b: PiecewiseQuartic, robot: Robot, path: EndClusteredPath,
                     bounds: Bounds, constrained: tuple[Quantity, ...]
                     ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Points u, every signal there, and per point the largest normalised value of the
    constrained quantities: DENSE_POINTS per interval, plus the peaks between them
    (:func:`_vertices`), every signal recomputed from fresh projected dynamics."""
    g = b.grid
    bounded = [q for q in dict.fromkeys(REPORTED + (Quantity.RIGID_TORQUE,) + constrained)
               if bounds.get(q) is not None]

    def usage(u: np.ndarray, vals: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Per point the worst constrained quantity, and every bounded column."""
        s = path.phi(u)
        cols, worst = [], np.zeros(u.size)
        for q in bounded:
            bound = bounds.get(q)
            assert bound is not None
            lo, hi = bound.at(s)
            r = normalised(vals[q.value], lo, hi)
            cols.append(r)
            if q in constrained:
                worst = np.maximum(worst, r.max(axis=1))
        return worst, (np.concatenate(cols, axis=1) if cols else np.zeros((u.size, 0)))

    t = np.linspace(0.0, 1.0, DENSE_POINTS + 1)[:-1]
    u = np.append((g.u[:-1, None] + g.h[:, None] * t[None, :]).ravel(), g.u[-1])
    pd = project_dynamics_sampled(robot, path, u)
    vals = evaluate_signals(pd, robot.stiffness, robot.motor_inertia, *b.states(u))
    worst, cols = usage(u, vals)
    new = np.setdiff1d(_vertices(u, cols), u)
    if new.size:
        vals_new = signals_at(b, robot, path, new, stencil=CHECK_STENCIL)[0]
        u_all = np.concatenate([u, new])
        order = np.argsort(u_all, kind="stable")
        u = u_all[order]
        vals = {k: np.concatenate([v, vals_new[k]])[order] for k, v in vals.items()}
        worst = np.concatenate([worst, usage(new, vals_new)[0]])[order]
    return u, vals, worst


def verify_plan(plan: Plan, resampled: tuple[np.ndarray, dict[str, np.ndarray]] | None = None
                ) -> Verification:
    """Recompute every bounded quantity on a dense resampling (:func:`dense_resampling`:
    fresh path-projected dynamics and the continuous b(u), not the solver's variables);
    report peak normalised values per quantity and joint.  ``resampled`` passes a
    resampling already computed for this plan's b."""
    if plan.b is None:
        raise ValueError("plan has no trajectory")
    u, vals = resampled if resampled is not None else dense_resampling(
        plan.b, plan.robot, plan.path, plan.bounds, plan.constrained)[:2]
    s = plan.path.phi(u)
    peaks, where, active = {}, {}, {}
    for q in tuple(dict.fromkeys(REPORTED + (Quantity.RIGID_TORQUE,) + plan.constrained)):
        bound = plan.bounds.get(q)
        if bound is None:
            continue
        lo, hi = bound.at(s)
        r = normalised(vals[q.value], lo, hi)
        peaks[q.value] = r.max(axis=0)
        where[q.value] = s[np.argmax(r, axis=0)]
        active[q.value] = [_ranges(s, r[:, i] >= ACTIVE) for i in range(r.shape[1])]
    return Verification(peaks=peaks, where_s=where,
                        constrained=tuple(q.value for q in plan.constrained
                                          if q.value in peaks), points=u.size,
                        active=active)
