"""Time-parametrize an existing joint trajectory (waypoints from a motion planner, e.g.
MoveIt's): the waypoints, with their joint names in any order, become a path through them,
planned like any other.  :func:`retime_plan` returns the :class:`~flextopp.Plan`;
:func:`retime` takes and returns plain data (lists, dicts), what a Python time-
parametrization adapter needs."""

from __future__ import annotations

import difflib
from typing import Any, Sequence

import numpy as np

from .cases import BUILTIN_NAMES, load_case
from .core.constraints import Bounds, Method
from .errors import InvalidInputError
from .model.robot import Robot
from .options import PlanOptions
from .path import Path, SplinePath, StraightPath
from .planner import plan
from .result import Plan

__all__ = ["waypoint_path", "retime_plan", "retime"]

#: consecutive waypoints closer than this (rad, max over joints) are one (a planner's
#: repeated point would make the interpolating spline's parameter step vanish)
REPEAT_TOL = 1e-9


def _robot_and_bounds(robot: Robot | str, bounds: Bounds | None) -> tuple[Robot, Bounds]:
    if isinstance(robot, str):
        if robot not in BUILTIN_NAMES:
            raise InvalidInputError("robot", f"unknown built-in robot; known: "
                                    f"{list(BUILTIN_NAMES)}", value=robot)
        case = load_case(robot)
        return case.robot, case.bounds if bounds is None else bounds
    if bounds is None:
        raise InvalidInputError("bounds", "give the bounds (a Robot has none of its own; a "
                                "built-in robot's name brings its defaults)")
    return robot, bounds


def waypoint_path(robot: Robot, joint_names: Sequence[str],
                  waypoints: Sequence[Sequence[float]] | np.ndarray) -> Path:
    """The path through ``waypoints`` (one row per waypoint, columns named by
    ``joint_names`` in any order, every joint of the robot once): a straight line for two
    waypoints, else the interpolating spline of degree 7 (5 for 6 or 7 waypoints) on the
    cumulative chord length.  Repeated consecutive waypoints count once."""
    names = [str(n) for n in joint_names]
    known = robot.joint_names
    for nm in names:
        if nm not in known:
            near = ([k for k in known if k.lower() == nm.lower()]
                    or difflib.get_close_matches(nm, known, n=1))
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise InvalidInputError("joint_names", f"no joint of robot {robot.name!r} has "
                                    f"this name{hint} (its joints: {known})", joint=nm,
                                    value=nm)
    for nm in known:
        if names.count(nm) != 1:
            raise InvalidInputError("joint_names", "every joint of the robot must be named "
                                    "once" + (" (missing)" if nm not in names else
                                               " (named twice)"), joint=nm, value=names)
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2 or w.shape[1] != len(names):
        raise InvalidInputError("waypoints", f"expected rows of {len(names)} positions",
                                value=list(w.shape))
    w = w[:, [names.index(nm) for nm in known]]
    keep = np.concatenate([[True], np.abs(np.diff(w, axis=0)).max(axis=1) > REPEAT_TOL])
    w = w[keep]
    if w.shape[0] < 2:
        raise InvalidInputError("waypoints", "the waypoints do not move", value=w.shape[0])
    if w.shape[0] == 2:
        return StraightPath(w[0], w[1])
    if w.shape[0] < 6:
        raise InvalidInputError("waypoints", "a path through 3 to 5 waypoints is not C^4 "
                                "by interpolation: give 2 (a straight line) or at least 6",
                                value=int(w.shape[0]))
    return SplinePath(w, degree=7 if w.shape[0] >= 8 else 5)


def retime_plan(robot: Robot | str, joint_names: Sequence[str],
                waypoints: Sequence[Sequence[float]] | np.ndarray,
                bounds: Bounds | None = None, method: Method | str = "ed",
                options: PlanOptions | None = None, **kwargs: Any) -> Plan:
    """:func:`flextopp.plan` on :func:`waypoint_path` (``robot``: a Robot, or a built-in's
    name, whose default bounds apply unless ``bounds`` is given); ``kwargs`` go to plan."""
    r, b = _robot_and_bounds(robot, bounds)
    return plan(r, waypoint_path(r, joint_names, waypoints), b, method, options=options,
                **kwargs)


def retime(robot: Robot | str, joint_names: Sequence[str],
           waypoints: Sequence[Sequence[float]], bounds: Bounds | None = None,
           method: Method | str = "ed", *, rate: float = 100.0,
           options: PlanOptions | None = None,
           constraints: Sequence[Any] = ()) -> dict[str, Any]:
    """Re-time ``waypoints`` and return plain data: status, message, duration (s), and at
    ``rate`` Hz ``time_from_start`` (s), the link ``positions``, ``velocities``,
    ``accelerations`` in the caller's joint order (``joint_names``) and, in the robot's
    motor order (``motor_names``, :attr:`Robot.motor_names`), ``motor_positions``,
    ``motor_velocities``, ``motor_efforts`` (lists; None where the plan has no
    trajectory).  ``constraints``: user and Cartesian constraints (:class:`flextopp.Constraint`)."""
    p = retime_plan(robot, joint_names, waypoints, bounds, method, options,
                    constraints=constraints)
    out: dict[str, Any] = {"status": p.status.value, "message": p.message,
                           "duration": p.duration if p.b is not None else None,
                           "joint_names": [str(n) for n in joint_names],
                           "motor_names": p.robot.motor_names}
    keys = ("time_from_start", "positions", "velocities", "accelerations", "motor_positions",
            "motor_velocities", "motor_efforts")
    if p.b is None:
        return {**out, **{k: None for k in keys}}
    tr = p.sample(rate)
    order = [p.robot.joint_names.index(str(n)) for n in joint_names]
    sig = tr.signals
    vals = (tr.t, tr.q[:, order], sig["link_velocity"][:, order],
            sig["link_acceleration"][:, order], sig["motor_angle"], sig["motor_velocity"],
            sig["motor_torque"])
    return {**out, **{k: np.asarray(v).tolist() for k, v in zip(keys, vals)}}
