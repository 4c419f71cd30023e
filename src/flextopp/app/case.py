"""A case as the command line and the library plan it: :class:`CaseFile` (robot, path,
bounds, method, options, boundary states, constraints) and :class:`Output` (where a plan is
written), without the case-file schema (pydantic is imported for case files only,
:mod:`flextopp.app.casefile`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np

from ..cases import load_case
from ..core.constraints import Bounds, Method
from ..core.path_constraints import Constraint as PathConstraint
from ..core.quantities import Quantity
from ..errors import InvalidInputError
from ..model.robot import Robot
from ..options import PlanOptions
from ..path import Path
from ..path.states import PathState

__all__ = ["CaseFile", "Output"]


# =============================================================================== the result
@dataclass(frozen=True)
class Output:
    """Where the CLI writes a plan (``None``: not written); ``rate`` in Hz for the sampled
    trajectory (CSV, NPZ, YAML)."""

    rate: float = 1000.0
    csv: str | None = None
    npz: str | None = None
    json: str | None = None
    yaml: str | None = None
    plot: str | None = None
    #: a rosbag2 of the trajectory: "NAME.mcap" or "NAME.db3" writes the bag folder NAME
    bag: str | None = None
    #: a control_msgs/action/FollowJointTrajectory goal (YAML) of the motor references
    goal: str | None = None
    #: the ROS messages' motor names: the joint's name and this (a pair's motors 1, 2 after)
    motor_suffix: str = "_motor"
    #: the JointTrajectory YAML in ROS 1's fields (secs/nsecs, a header seq)
    ros1: bool = False
    #: the figure's horizontal axis: "s" (path coordinate) or "t" (time)
    plot_x: str = "s"

    def __post_init__(self) -> None:
        if self.plot_x not in ("s", "t"):
            raise InvalidInputError("output.plot_x", "the figure's axis is 's' (path "
                                    "coordinate) or 't' (time)", value=self.plot_x)
        r = self.rate
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not (np.isfinite(r)
                                                                           and r > 0):
            raise InvalidInputError("output.rate", "sampling rate must be a positive number "
                                    "of Hz", value=r)
        sfx = self.motor_suffix
        if not isinstance(sfx, str) or not all(ch.isalnum() and ch.isascii() or ch == "_"
                                               for ch in sfx):
            raise InvalidInputError("output.motor_suffix", "a ROS name takes letters, digits "
                                    "and underscores only", value=sfx)


@dataclass(frozen=True, eq=False)
class CaseFile:
    """A validated case: everything :func:`flextopp.plan` needs, plus the outputs."""

    robot: Robot
    path: Path
    bounds: Bounds
    method: Method = Method.ED
    options: PlanOptions = field(default_factory=PlanOptions)
    extra: tuple[Quantity, ...] = ()
    output: Output = field(default_factory=Output)
    source: FsPath | None = None    #: the case file, or None for a built-in case
    start: PathState | None = None  #: boundary states ([start], [end]; None: rest)
    end: PathState | None = None
    #: the Cartesian bounds ([[cartesian]]), :class:`flextopp.Constraint` s
    constraints: tuple[PathConstraint, ...] = ()

    @classmethod
    def from_builtin(cls, name: str) -> "CaseFile":
        """A built-in robot with its default path and bounds, method ED at its grid."""
        case = load_case(name)
        return cls(robot=case.robot, path=case.path, bounds=case.bounds, method=Method.ED,
                   options=PlanOptions(grid=case.grid))


