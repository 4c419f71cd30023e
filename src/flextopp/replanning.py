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
"""

from __future__ import annotations

from dataclasses import replace

from .errors import InvalidInputError
from .options import PlanOptions
from .path.states import PathState, RobotState, SubPath
from .planner import plan
from .result import Plan
from .transcription.boundary import SampledMotion, path_state_from_robot

__all__ = ["replan", "REPLAN_TOLERANCE"]

#: default tolerance of a measured state's projection (see the module docstring): 5 %
REPLAN_TOLERANCE = 0.05


def given_path(previous: Plan):
    """The path given to the first plan of a chain of re-plans (a re-plan's own path is the
    sub-path from its start)."""
    base = previous.path.base
    return base.base if isinstance(base, SubPath) and previous.span != (0.0, 1.0) else base


def replan(previous: Plan, state: RobotState | PathState, *,
           options: PlanOptions | None = None,
           tolerance: float = REPLAN_TOLERANCE) -> Plan:
    """The rest of ``previous``'s path planned from ``state`` (a measured
    :class:`RobotState`, or a :class:`PathState` with its ``s`` on the path given to the
    first plan), warm-started from ``previous``'s motion, with its quantities bounded (its
    method's and ``extra``'s); ``options``: by default the previous plan's, on its grid and
    without the accuracy estimate (a re-plan is about latency)."""
    if not isinstance(previous, Plan) or previous.b is None:
        raise InvalidInputError("previous", "a plan with a trajectory is needed",
                                value=type(previous).__name__ if not isinstance(previous, Plan)
                                else previous.status.value)
    if any(getattr(previous.bounds, name, None) is not None
           and getattr(previous.bounds, name).s_table is not None
           for name in previous.bounds.__dataclass_fields__) and previous.span != (0.0, 1.0):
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
    if options is None:
        base = previous.options or PlanOptions(dense_tolerance=previous.dense_tolerance)
        options = replace(base, grid=previous.grid, accuracy=False)
    return plan(robot, path, previous.bounds, previous.method, extra=previous.constrained,
                options=options, start=state, constraints=previous.constraints)
