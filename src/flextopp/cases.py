"""Built-in robots and cases of docs/reference-robots.md: ``qb-2dof``, ``qb-2dof-vertical``,
``qbmove-2dof``, ``panda-sea``.  Each carries its robot, default path and default bounds."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .core.constraints import Bound, Bounds
from .errors import RobotModelError
from .path import Path, StraightPath
from .model.robot import Robot
from .model.pairs import AntagonisticPair
from .model.springs import QBMOVE_A, QBMOVE_K

__all__ = ["BuiltinCase", "BUILTIN_NAMES", "load_robot", "load_case", "qbmove_presets"]


@dataclass(frozen=True, eq=False)
class BuiltinCase:
    name: str
    description: str
    robot: Robot
    path: Path
    bounds: Bounds
    #: extra IC bounds (jerk, snap) live in ``bounds`` too; ``grid`` is the paper's N
    grid: int = 150


_QB_URDF = "asr_twodof_description/urdf/TwoDofs.urdf"
_QB_K = (3.7092, 2.1392)
_QB_B = (0.0231, 0.0231)
_PANDA_URDF = "panda_description/urdf/panda.urdf"
_PANDA_K = (2000.0, 2000.0, 1500.0, 1500.0, 500.0, 500.0, 500.0)
_PANDA_B = (0.4, 0.4, 0.3, 0.3, 0.1, 0.1, 0.1)

BUILTIN_NAMES = ("qb-2dof", "qb-2dof-vertical", "qbmove-2dof", "panda-sea")


def qbmove_presets(stiffness: tuple[float, ...] = _QB_K) -> tuple[float, ...]:
    """The qbmove presets p whose stiffness at rest, 2 k a cosh(a p), is ``stiffness``
    (default the paper's K1, K2: p = 0.5978, 0.5366 rad)."""
    return tuple(float(np.arccosh(K / (2 * QBMOVE_K * QBMOVE_A)) / QBMOVE_A)
                 for K in stiffness)


def load_robot(name: str) -> Robot:
    """A built-in robot by name (see :data:`BUILTIN_NAMES`)."""
    if name == "qb-2dof":
        # both joint axes are vertical: gravity is normal to the plane of motion
        return Robot.from_example_robot_data(_QB_URDF, _QB_K, _QB_B, name=name)
    if name == "qb-2dof-vertical":
        return Robot.from_example_robot_data(_QB_URDF, _QB_K, _QB_B, name=name,
                                             gravity=(0.0, -9.81, 0.0))
    if name == "qbmove-2dof":
        # the paper's arm with a qbmove-like antagonistic VSA per joint: two motors, each
        # with B = 0.0231 kg m^2 and its own spring k sinh(a (theta_i - q))
        arm = Robot.from_example_robot_data(_QB_URDF, _QB_K, _QB_B, name=name)
        return arm.with_springs([AntagonisticPair.qbmove(p) for p in qbmove_presets()])
    if name == "panda-sea":
        return Robot.from_example_robot_data(
            _PANDA_URDF, _PANDA_K, _PANDA_B, name=name,
            locked_joints=("panda_finger_joint1", "panda_finger_joint2"))
    raise RobotModelError("robot", f"unknown built-in robot; known: {list(BUILTIN_NAMES)}",
                          value=name)


def _qb_bounds() -> Bounds:
    return Bounds(
        link_velocity=Bound.symmetric([6.0, 6.0]),
        link_acceleration=Bound.symmetric([50.0, 50.0]),
        link_jerk=Bound.symmetric([400.0, 400.0]),
        link_snap=Bound.symmetric([500.0, 500.0]),
        motor_angle=Bound.symmetric([1.75, 1.75]),
        motor_velocity=Bound.symmetric([3.0, 3.0]),
        motor_torque=Bound.symmetric([3.0, 3.0]),
        elastic_deflection=Bound.symmetric([np.pi, np.pi]),
    )


def load_case(name: str) -> BuiltinCase:
    """A built-in case: robot, default path and default bounds of docs/reference-robots.md."""
    robot = load_robot(name)
    if name == "qbmove-2dof":
        path = StraightPath(np.full(2, -np.pi / 4), np.full(2, np.pi / 4))
        bounds = replace(_qb_bounds(), elastic_deflection=Bound.symmetric([0.8, 0.8]))
        return BuiltinCase(name, "the paper's planar 2R arm with a qbmove-like VSA per joint "
                           "(two motors, sinh springs, presets for the paper's K at rest), "
                           "both joints -pi/4 -> pi/4, horizontal", robot, path, bounds)
    if name.startswith("qb-2dof"):
        path = StraightPath(np.full(2, -np.pi / 4), np.full(2, np.pi / 4))
        desc = ("paper's planar 2R SEA arm, both joints -pi/4 -> pi/4"
                + (", gravity in the plane of motion" if name.endswith("vertical") else
                   ", horizontal"))
        return BuiltinCase(name, desc, robot, path, _qb_bounds())
    # panda-sea
    q_r = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
    delta = np.array([1.0, 0.6, 1.0, 0.8, 1.0, 0.8, 1.0])
    path = StraightPath(q_r - delta / 2, q_r + delta / 2)
    vel = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
    lo, hi = robot.position_limits
    bounds = Bounds(
        link_velocity=Bound.symmetric(vel),
        link_acceleration=Bound.symmetric([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]),
        motor_velocity=Bound.symmetric(vel),
        motor_torque=Bound.symmetric([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]),
        motor_angle=Bound(lower=lo, upper=hi),
        elastic_deflection=Bound.symmetric(np.full(7, 0.05)),
    )
    return BuiltinCase(name, "Franka Panda arm with series-elastic joints (7 DoF)", robot,
                       path, bounds)
