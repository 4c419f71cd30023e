"""Dense verification, independent of the solver: every bounded quantity recomputed from the
continuous b(u) and fresh path-projected dynamics on a dense resampling."""

from __future__ import annotations

import numpy as np

from .core.constraints import Bounds
from .core.quantities import Quantity
from .model.robot import Robot
from .path import EndClusteredPath
from .result import PEAK_TOLERANCE, Plan, Verification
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


#: dense resampling: points per grid interval everywhere, then FINE points per interval in
#: the intervals where a constrained quantity comes within NEAR of its bound (a narrow peak
#: between two coarse points is found there)
DENSE_POINTS = 10
FINE_POINTS = 40
NEAR = 0.98


def dense_resampling(b: PiecewiseQuartic, robot: Robot, path: EndClusteredPath,
                     bounds: Bounds, constrained: tuple[Quantity, ...]
                     ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Points u, every signal there, and per point the largest normalised value of the
    constrained quantities: DENSE_POINTS per interval, refined to FINE_POINTS in the
    intervals where a constrained quantity is near its bound."""
    g = b.grid

    def worst(u: np.ndarray, vals: dict[str, np.ndarray]) -> np.ndarray:
        s = path.phi(u)
        r = np.zeros(u.size)
        for q in constrained:
            bound = bounds.get(q)
            if bound is not None:
                lo, hi = bound.at(s)
                r = np.maximum(r, normalised(vals[q.value], lo, hi).max(axis=1))
        return r

    u = np.unique(np.concatenate([np.linspace(g.u[j], g.u[j + 1], DENSE_POINTS + 1)
                                  for j in range(g.N)]))
    vals = signals_at(b, robot, path, u, stencil=CHECK_STENCIL)[0]
    r = worst(u, vals)
    j, _ = g.locate(u)
    near = np.zeros(g.N, dtype=bool)
    hot = r > NEAR
    near[j[hot]] = True
    near[np.clip(j[hot] - 1, 0, g.N - 1)] = True          # nodes belong to both intervals
    if near.any():
        fine = np.concatenate([np.linspace(g.u[k], g.u[k + 1], FINE_POINTS + 1)
                               for k in np.flatnonzero(near)])
        new = np.setdiff1d(np.round(fine, 15), np.round(u, 15))
        if new.size:
            vals_new = signals_at(b, robot, path, new, stencil=CHECK_STENCIL)[0]
            u_all = np.concatenate([u, new])
            order = np.argsort(u_all, kind="stable")
            u = u_all[order]
            vals = {k: np.concatenate([v, vals_new[k]])[order] for k, v in vals.items()}
            r = np.concatenate([r, worst(new, vals_new)])[order]
    return u, vals, r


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
