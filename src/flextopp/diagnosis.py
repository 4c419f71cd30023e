"""Why a problem is infeasible, before and after solving: the static checks at the ends
(a quantity's value at rest, a boundary state in motion), the screening of every constraint
point for a state that meets the bounds, and the most violated row at a solver's last
iterate, each as an :class:`~flextopp.result.Infeasibility` that names the bound, the joint
(or motor, or a constraint's component) and where in s."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .core.constraints import CanonicalConstraint
from .core.elastic import SpringForm, evaluate_any
from .core.quantities import LinearForm, Quantity
from .model.robot import Robot
from .result import Infeasibility
from .transcription.boundary import end_state_violation
from .transcription.problem import Transcription
from .transcription.quartic import PiecewiseQuartic
from .transcription.screening import screen
from .verify import normalised

__all__ = ["static_check", "screened", "worst_violation", "user_key", "RANGE_TOL"]


def static_value(c: CanonicalConstraint, e: int) -> np.ndarray:
    """The row's value per joint at point e at rest (b = a1 = a2 = a3 = 0)."""
    f = c.form
    if isinstance(f, SpringForm):
        z = np.zeros(1)
        return f.points(slice(e, e + 1)).evaluate(z, z, z, z)[0]
    return 0.0 * f.coeffs[e, :, 0] if f.sqrt_b else f.coeffs[e, :, 0]


def static_check(tr: Transcription) -> Infeasibility | None:
    """Before solving, at both ends.  At rest every quantity takes its static value (the
    constant coefficient).  At an end in motion the boundary state fixes (b, a1, a2) up to
    the order the bounds need (:func:`flextopp.transcription.boundary.fixed_count`): every
    row that depends on no other state has a value there, and must lie within its bound
    (up to BOUNDARY_TOLERANCE, inside which the transcription widens the bound at that point);
    a row linear in one free state leaves it an interval, and these intervals must meet."""
    u, s, names = tr.u, tr.s, tr.robot.joint_names
    for which, state, e in (("start", tr.start, 0), ("end", tr.end, u.size - 1)):
        if state.is_rest:
            for c in tr.bound_rows:
                static = static_value(c, e)
                for i, v in enumerate(static):
                    if not (c.lower[e, i] <= v <= c.upper[e, i]):
                        return Infeasibility(c.key, c.column_names(tr.robot)[i],
                                             float(s[e]),
                                             float(v), float(c.lower[e, i]),
                                             float(c.upper[e, i]),
                                             "static value at rest, before solving")
            continue
        bad = end_state_violation(tr.bound_rows, tr.path, e, which, state, names)
        if bad is not None:
            c, i, v, lo, hi, why = bad
            return Infeasibility(c.key, c.column_names(tr.robot)[i], float(s[e]), float(v),
                                 float(lo), float(hi),
                                 f"{why} at the {which} state (s_dot = {state.s_dot:.6g}, "
                                 f"s_ddot = {state.s_ddot:.6g}, s_dddot = "
                                 f"{state.s_dddot:.6g}), before solving")
    return None


def screened(tr: Transcription) -> Infeasibility | None:
    """The necessary condition of :func:`flextopp.transcription.screening.screen` at every
    constraint point, as an infeasibility over the failing range of s (on the rows of the
    bounds: the boundary states are checked by :func:`static_check`)."""
    bad = screen(tr.bound_rows)
    if bad is None:
        return None
    c, j, e, s = bad.constraint, bad.joint, bad.first, tr.s
    assert isinstance(c.form, LinearForm)           # screen() reads the linear rows
    value = 0.0 if c.form.sqrt_b else bad.value
    return Infeasibility(c.key, c.column_names(tr.robot)[j], float(s[e]), value,
                         float(c.lower[e, j]), float(c.upper[e, j]),
                         "no state of the motion meets the bounds of link velocity, "
                         "acceleration and the acceleration-level quantities there (checked "
                         "before solving)", s_end=float(s[bad.last]))


def user_key(tr: Transcription, q: Quantity) -> str:
    """The bound's name as the user set it (R's rigid_torque falls back to motor_torque)."""
    if q is Quantity.RIGID_TORQUE and tr.bounds.rigid_torque is None:
        return Quantity.MOTOR_TORQUE.value
    return q.value


def worst_violation(canon: list[CanonicalConstraint], b: PiecewiseQuartic, u: np.ndarray,
                     s: np.ndarray, robot: Robot, reason: str) -> Infeasibility:
    """The most violated row at the solver's last iterate: its bound, joint, value and, where
    the same row is violated at neighbouring constraint points too, the range of s."""
    st = b.states(u)
    best = None
    for c in canon:
        v = evaluate_any([c.form], *st)[0]
        r = normalised(v, c.lower, c.upper)
        e, i = np.unravel_index(np.argmax(r), r.shape)
        if best is None or r[e, i] > best[0]:
            out = r[:, i] > 1.0 + RANGE_TOL
            lo_e = hi_e = int(e)
            if out[e]:
                while lo_e > 0 and out[lo_e - 1]:
                    lo_e -= 1
                while hi_e < out.size - 1 and out[hi_e + 1]:
                    hi_e += 1
            best = (r[e, i], Infeasibility(c.key, c.column_names(robot)[i], float(s[e]),
                                           float(v[e, i]), float(c.lower[e, i]),
                                           float(c.upper[e, i]), reason,
                                           s_end=float(s[hi_e]) if hi_e > lo_e else None))
            if hi_e > lo_e:
                # the range's start and end; the value is the worst one in it, at s[e]
                best = (best[0], replace(best[1], s=float(s[lo_e]), s_worst=float(s[e])))
    assert best is not None
    return best[1]


#: a row counts as violated in the range of s an infeasibility names above 1 + RANGE_TOL of
#: its normalised bound (the solvers' own tolerances are ~1e-8)
RANGE_TOL = 1e-6


