"""Re-planning the rest of a motion from a measured state (docs/method.md §12).

``replan(previous, state)`` plans the remaining path from ``state`` with the previous plan's
robot, bounds, method, constraints and options, warm-started from the previous plan's motion
(its path speed s_dot(s) on the remaining path: the banded solver's start, so that a
re-plan from a state on or near the previous motion starts next to its solution).

A measured :class:`~flextopp.RobotState` is projected onto the path
(:func:`flextopp.transcription.boundary.path_state_from_robot`): s is the closest point of
the path to q; s_dot the least-squares fit of q_dot = q' s_dot; s_ddot and s_dddot the
least-squares fits of the elastic torque psi(theta - q) = m s_ddot + c s_dot^2 + g and of
its rate, by the planner's own model.  ``tolerance`` bounds how far the measurement may be
from what that model can explain (off the path in rad; the fits' residuals relative to the
measured vectors): a robot whose springs or inertias differ from the model's by a few per
cent needs a few per cent here.

``margin`` keeps headroom inside bounds for the loop that executes the plan (docs/method.md
§12): each named bound is narrowed about its middle by that fraction of its width.  A
measured state may already lie beyond a narrowed bound (the feedback used the headroom it
was kept for); that bound is then widened at the start to the state's own value and back to
its narrowed value over the path the motion covers in :data:`RECOVERY` seconds at the
start's speed, never past the bound given.  The re-plan holds the narrowed bounds elsewhere:
they are its :attr:`~flextopp.Plan.bounds` (and its verification's); its
:attr:`~flextopp.Plan.given_bounds` are the bounds given, which a re-plan of it narrows again
(not the narrowed ones twice); its message says what was kept and widened.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from .core.constraints import Bound, Bounds
from .core.dynamics import project_dynamics
from .core.elastic import robot_signals
from .core.quantities import Quantity
from .errors import InvalidInputError
from .model.robot import Robot
from .options import PlanOptions
from .path.base import Path
from .path.states import PathState, RobotState, SubPath
from .planner import plan
from .result import Plan
from .transcription.boundary import SampledMotion, path_state_from_robot

__all__ = ["replan", "REPLAN_TOLERANCE", "RECOVERY", "MARGIN_QUANTITIES"]

#: default tolerance of a measured state's projection (see the module docstring): 5 %
REPLAN_TOLERANCE = 0.05

#: s: a bound the state starts beyond (once narrowed by the margin) is back at its narrowed
#: value where the motion at the start's speed would be after this time (10 control periods
#: at 1 kHz: the motor's torque changes its velocity by 3 % of its bound in 0.2 ms on qb-2dof,
#: so the return is not what limits the motion)
RECOVERY = 0.01

#: what a margin given as one number applies to: the quantities the motors' feedback loop
#: moves (its torque, and the velocity it corrects)
MARGIN_QUANTITIES = (Quantity.MOTOR_TORQUE, Quantity.MOTOR_VELOCITY)


def _margins(margin: float | Mapping[str, float], bounds: Bounds,
             constrained: tuple[Quantity, ...]) -> dict[Quantity, float]:
    """The margin per bounded quantity (validated: a fraction in [0, 0.5), a quantity the
    plan bounds)."""
    def held(q: Quantity) -> bool:
        return q in constrained and bounds.get(q) is not None

    items = ({q: margin for q in MARGIN_QUANTITIES if held(q)}
             if not isinstance(margin, Mapping) else dict(margin))
    out: dict[Quantity, float] = {}
    for key, value in items.items():
        try:
            q = Quantity(key)
        except ValueError:
            raise InvalidInputError("margin", "unknown quantity", value=key) from None
        name = f"margin.{q.value}"
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise InvalidInputError(name, "expected a fraction of the bound's width",
                                    value=value) from None
        if not (np.isfinite(v) and 0.0 <= v < 0.5):
            raise InvalidInputError(name, "must be a fraction in [0, 0.5) of the bound's "
                                    "width", value=v)
        if not held(q):
            raise InvalidInputError(name, "the plan does not bound this quantity", value=v)
        if v > 0.0:
            out[q] = v
    return out


def _narrowed(b: Bound, m: float) -> Bound:
    mid, half = 0.5 * (b.lower + b.upper), 0.5 * (b.upper - b.lower) * (1.0 - m)
    return Bound(lower=mid - half, upper=mid + half, s_table=b.s_table)


def _with_margin(robot: Robot, path: Path, bounds: Bounds, state: PathState,
                 margins: dict[Quantity, float]) -> tuple[Bounds, list[str]]:
    """``bounds`` with the margins kept, each narrowed bound the state starts beyond widened
    to the state's value at its s and back over :data:`RECOVERY` s (never past the bound
    given); and what was done, for the plan's message."""
    if not margins:
        return bounds, []
    assert state.s is not None
    s0, sd = float(state.s), float(state.s_dot)
    # the state's values of the narrowed quantities at s0 (b = s_dot^2, a1 = b', a2 = b'';
    # a quantity that depends on a3, i.e. on the fourth derivative of s, is free there)
    values: dict[Quantity, np.ndarray] = {}
    if sd > 0.0:
        pd = project_dynamics(robot, path, np.array([s0]))
        b, a1, a2 = (np.array([v]) for v in (sd * sd, 2.0 * state.s_ddot,
                                             2.0 * state.s_dddot / sd))
        v0, v1 = (robot_signals(pd, robot, b, a1, a2, np.array([a3]), tuple(margins))
                  for a3 in (0.0, 1.0))
        for q in margins:
            if np.array_equal(v0[q.value], v1[q.value]):
                x = v0[q.value][0]
                if x.size != robot.n:                  # per motor: its joint's bound
                    cols = robot.motor_joints
                    x = np.stack([[x[cols == j].min() for j in range(robot.n)],
                                  [x[cols == j].max() for j in range(robot.n)]])
                else:
                    x = np.stack([x, x])
                values[q] = x
    s1 = min(s0 + sd * RECOVERY, 0.5 * (s0 + 1.0))
    if not s1 > s0:                     # (a speed too small for a ramp: nothing to widen)
        values = {}
    kw, notes = {}, []
    for q, m in margins.items():
        given = bounds.get(q)
        assert given is not None
        tight = _narrowed(given, m)
        kw[q.value] = tight
        notes.append(f"{q.value} {100 * m:g} %")
        if q not in values:
            continue
        lo_x, hi_x = values[q]
        glo, ghi = (a[0] for a in given.at(np.array([s0])))
        tlo, thi = (a[0] for a in tight.at(np.array([s0])))
        wide_lo, wide_hi = lo_x < tlo, hi_x > thi
        if not (wide_lo.any() or wide_hi.any()):
            continue
        # (a relative step keeps the state's own value inside its widened bound; then no
        # further than the bound given)
        lo0 = np.where(wide_lo, np.maximum(lo_x - 1e-9 * np.abs(lo_x), glo), tlo)
        hi0 = np.where(wide_hi, np.minimum(hi_x + 1e-9 * np.abs(hi_x), ghi), thi)
        table = np.unique(np.concatenate([[0.0, s0, s1, 1.0], given.s_table
                                          if given.s_table is not None else []]))
        lo, hi = tight.at(table)
        g_lo, g_hi = given.at(table)
        at0 = table == s0
        lo[at0], hi[at0] = lo0, hi0
        inside = (table > s0) & (table < s1)     # (a table point inside the ramp)
        w = ((table[inside] - s0) / (s1 - s0))[:, None]
        lo[inside] = np.where(wide_lo, np.maximum((1 - w) * lo0 + w * lo[inside],
                                                  g_lo[inside]), lo[inside])
        hi[inside] = np.where(wide_hi, np.minimum((1 - w) * hi0 + w * hi[inside],
                                                  g_hi[inside]), hi[inside])
        kw[q.value] = Bound(lower=lo, upper=hi, s_table=table)
        joints = [robot.joint_names[j] for j in np.flatnonzero(wide_lo | wide_hi)]
        notes[-1] += f" (widened at the start for {', '.join(joints)})"
    return replace(bounds, **kw), notes


def given_path(previous: Plan):
    """The path given to the first plan of a chain of re-plans (a re-plan's own path is the
    sub-path from its start)."""
    base = previous.path.base
    return base.base if isinstance(base, SubPath) and previous.span != (0.0, 1.0) else base


def replan(previous: Plan, state: RobotState | PathState, *,
           options: PlanOptions | None = None,
           tolerance: float = REPLAN_TOLERANCE,
           margin: float | Mapping[str, float] = 0.0) -> Plan:
    """The rest of ``previous``'s path planned from ``state`` (a measured
    :class:`RobotState`, or a :class:`PathState` with its ``s`` on the path given to the
    first plan), warm-started from ``previous``'s motion, with its quantities bounded (its
    method's and ``extra``'s); ``options``: by default the previous plan's, on its grid and
    without the accuracy estimate (a re-plan is about latency); ``margin``: the fraction of
    each bound's width kept free for the executing loop, one number for
    :data:`MARGIN_QUANTITIES` or one per quantity (see the module docstring)."""
    if not isinstance(previous, Plan) or previous.b is None:
        raise InvalidInputError("previous", "a plan with a trajectory is needed",
                                value=type(previous).__name__ if not isinstance(previous, Plan)
                                else previous.status.value)
    # the bounds to hold: those a re-plan with a margin was given (of the path given), else
    # the previous plan's own (a re-plan's are of its part of the path)
    given = previous.given_bounds if previous.given_bounds is not None else previous.bounds
    if previous.given_bounds is None and any(
            getattr(given, name, None) is not None and getattr(given, name).s_table is not None
            for name in given.__dataclass_fields__) and previous.span != (0.0, 1.0):
        raise InvalidInputError("previous", "re-planning a re-plan with bounds tabulated in "
                                "s: re-plan from the first plan (its bounds are of the "
                                "whole path)")
    path = given_path(previous)
    robot = previous.robot
    if robot.scheduled:
        raise InvalidInputError("previous.robot", "re-planning a robot whose preset changes "
                                "along the path: not yet (a schedule is of one whole path)")
    if isinstance(state, RobotState):
        state = path_state_from_robot(robot, path, state, tolerance=tolerance)
    if not isinstance(state, PathState):
        raise InvalidInputError("state", "expected a RobotState or a PathState",
                                value=type(state).__name__)
    if state.s is None:
        raise InvalidInputError("state.s", "a re-plan's state needs its path coordinate s")
    state = replace(state, origin=SampledMotion(previous.b, previous.path, previous.span,
                                                previous.seed))
    if not previous.end.is_rest:
        raise InvalidInputError("previous.end", "re-planning toward an end in motion: not "
                                "yet (re-plan to rest)", value=previous.end.derivatives())
    margins = _margins(margin, given, previous.constrained)
    if options is None:
        base = previous.options or PlanOptions(dense_tolerance=previous.dense_tolerance)
        options = replace(base, grid=previous.grid, accuracy=False)
    bounds, kept = _with_margin(robot, path, given, state, margins)
    new = plan(robot, path, bounds, previous.method, extra=previous.constrained,
               options=options, start=state, constraints=previous.constraints)
    if not kept:
        return new
    # (its bounds and verification are the narrowed ones it was planned with; given_bounds
    # are what a re-plan of it narrows again)
    return replace(new, given_bounds=given,
                   message=new.message + "; margin kept: " + ", ".join(kept))
