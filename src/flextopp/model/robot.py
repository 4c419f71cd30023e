"""Stage 1 of the pipeline: the robot model.

A :class:`Robot` couples a rigid-body Pinocchio model (links) with a diagonal joint stiffness
``K`` and a diagonal reflected motor inertia ``B`` (Spong's reduced flexible-joint model,
docs/formulation.md §1)::

    M(q) q'' + C(q, q') q' + G(q) + K (q - theta) = 0        (link side)
    B theta'' + K (theta - q) = tau_m                          (motor side)

Units are SI: rad, N*m/rad for ``K``, kg*m^2 for ``B``.  A joint's spring may be nonlinear,
K (q - theta) replaced by -psi(theta - q) (:mod:`flextopp.model.springs`; ``springs``); ``K``
is then its stiffness at rest, psi'(0).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InvalidInputError, RobotModelError
from .pairs import AntagonisticPair
from .springs import LinearSpring, Spring, check_springs

__all__ = ["Robot", "example_robot_data_dir", "check_joint_vector"]


def example_robot_data_dir() -> Path:
    """Folder holding the robots shipped by the ``example-robot-data`` package."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:  # pragma: no cover - declared dependency
        raise RobotModelError("robot", "the example-robot-data package is not installed") from exc
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not root.is_dir():  # pragma: no cover - depends on the wheel layout
        raise RobotModelError("robot", "example-robot-data robots folder not found",
                              value=str(root))
    return root


def check_joint_vector(field_name: str, values: Sequence[float] | np.ndarray | float,
                       joint_names: Sequence[str], *, positive: bool = False,
                       nonnegative: bool = False) -> np.ndarray:
    """Broadcast ``values`` to one finite float per joint, or raise :class:`InvalidInputError`.

    A scalar applies to every joint.  The error names the field, the joint and the value.
    """
    n = len(joint_names)
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(field_name, "expected numbers", value=values) from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InvalidInputError(field_name, f"expected {n} values (one per joint "
                                f"{list(joint_names)}), got shape {arr.shape}",
                                value=np.asarray(values).tolist())
    for i, v in enumerate(arr):
        if not np.isfinite(v):
            raise InvalidInputError(field_name, "value is not finite", joint=joint_names[i],
                                    value=float(v))
        if positive and not v > 0:
            raise InvalidInputError(field_name, "value must be strictly positive",
                                    joint=joint_names[i], value=float(v))
        if nonnegative and v < 0:
            raise InvalidInputError(field_name, "value must be non-negative",
                                    joint=joint_names[i], value=float(v))
    return arr


@dataclass(frozen=True, eq=False)
class Robot:
    """Rigid links from Pinocchio plus series-elastic joints.

    Build with :meth:`from_urdf`, :meth:`from_example_robot_data` or
    :func:`flextopp.cases.load_robot`.  Only revolute/prismatic 1-DoF joints are supported
    (``nq == nv``).
    """

    model: pin.Model
    stiffness: np.ndarray          #: K, N*m/rad, one per joint
    motor_inertia: np.ndarray      #: B, kg*m^2 (reflected through the gear), one per joint
    name: str = "robot"
    source: str = ""
    #: the joints' springs (default, or empty: linear, K = stiffness); with nonlinear ones
    #: ``stiffness`` must be their stiffness at rest (:meth:`with_springs` sets both)
    springs: tuple[Spring, ...] = ()
    _pool_cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.model.nq != self.model.nv:
            raise RobotModelError("robot", "only joints with nq == nv (revolute, prismatic) "
                                  "are supported", value=(self.model.nq, self.model.nv))
        names = self.joint_names
        object.__setattr__(self, "stiffness",
                           check_joint_vector("stiffness", self.stiffness, names, positive=True))
        object.__setattr__(self, "motor_inertia",
                           check_joint_vector("motor_inertia", self.motor_inertia, names,
                                              positive=True))
        self.stiffness.setflags(write=False)
        self.motor_inertia.setflags(write=False)
        K = self.stiffness
        springs = self.springs
        if not springs or all(sp.is_linear for sp in check_springs(springs, names)):
            # linear springs follow ``stiffness`` (a replace() of it keeps them in step)
            springs = tuple(LinearSpring(float(k)) for k in K)
        else:
            for i, sp in enumerate(springs):
                if abs(sp.rest_stiffness - K[i]) > 1e-9 * K[i]:
                    raise InvalidInputError("stiffness", f"must be the spring's stiffness "
                                            f"at rest, {sp.rest_stiffness:.12g} N*m/rad "
                                            "(Robot.with_springs sets it)", joint=names[i],
                                            value=float(K[i]))
        object.__setattr__(self, "springs", tuple(springs))

    def with_springs(self, springs: "Spring | list[Spring] | tuple[Spring, ...]") -> "Robot":
        """This robot with other springs (one for every joint, or one per joint), the
        stiffness at rest taken from them."""
        sp = (springs,) * self.n if isinstance(springs, Spring) else tuple(springs)
        sp = check_springs(sp, self.joint_names)
        return replace(self, springs=sp,
                       stiffness=np.array([s.rest_stiffness for s in sp], dtype=float))

    @property
    def linear_springs(self) -> bool:
        """Whether every spring is linear (Spong's model exactly)."""
        return all(s.is_linear for s in self.springs)

    # ------------------------------------------------------------------ motors
    @property
    def has_pairs(self) -> bool:
        """Whether a joint is driven by two motors (an :class:`AntagonisticPair`)."""
        return any(s.motors == 2 for s in self.springs)

    @property
    def scheduled(self) -> bool:
        """Whether a pair's preset changes along the path (a :class:`PresetSchedule`)."""
        return any(getattr(s, "schedule", None) is not None for s in self.springs)

    @property
    def motor_joints(self) -> np.ndarray:
        """The joint of each motor column: one column per joint, two for a joint with an
        antagonistic pair (its motors 1 and 2, side by side).  The motor-side quantities
        (motor angle, velocity, acceleration and torque, the spring deflection) have one
        column per motor, the others one per joint."""
        return np.array([i for i, s in enumerate(self.springs) for _ in range(s.motors)],
                        dtype=np.int64)

    @property
    def motor_sides(self) -> np.ndarray:
        """Per motor column: 0 for a joint's only motor, +1 / -1 for motor 1 / 2 of a pair
        (theta_i = theta_eq + side * preset)."""
        return np.array([side for s in self.springs
                         for side in ((0,) if s.motors == 1 else (1, -1))], dtype=np.int64)

    @property
    def motor_offsets(self) -> np.ndarray:
        """Per motor column: theta_i - theta_eq, side * preset for the motors of a pair (its
        constant preset, or its schedule's first), 0 for a joint's only motor."""
        return np.array([s.offset(side) if isinstance(s, AntagonisticPair) else 0.0
                         for s in self.springs
                         for side in ((0,) if s.motors == 1 else (1, -1))], dtype=float)

    @property
    def motor_names(self) -> list[str]:
        """Per motor column: the joint's name, or ``<joint>.m1`` / ``<joint>.m2``."""
        return [nm if s.motors == 1 else f"{nm}.m{k}" for nm, s in zip(self.joint_names,
                                                                        self.springs)
                for k in range(1, s.motors + 1)]

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_urdf(cls, urdf: str | os.PathLike, stiffness: Sequence[float] | float,
                  motor_inertia: Sequence[float] | float, *,
                  locked_joints: Sequence[str] = (),
                  gravity: Sequence[float] | None = None, name: str | None = None,
                  reference_configuration: Sequence[float] | None = None) -> "Robot":
        """Load a URDF file; ``locked_joints`` are frozen at ``reference_configuration``
        (default: zero).  ``gravity`` (m/s^2, world frame) overrides the default (0, 0, -9.81).
        """
        path = Path(urdf)
        if not path.is_file():
            raise RobotModelError("urdf", "file not found", value=str(path))
        try:
            model = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises plain ValueError/RuntimeError
            raise RobotModelError("urdf", f"cannot parse URDF: {exc}", value=str(path)) from exc
        model = _lock(model, locked_joints, reference_configuration)
        if gravity is not None:
            g = np.asarray(gravity, dtype=float)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise InvalidInputError("gravity", "expected 3 finite numbers (m/s^2)",
                                        value=np.asarray(gravity).tolist())
            model.gravity.linear = g
        return cls(model=model, stiffness=np.asarray(stiffness, dtype=float),
                   motor_inertia=np.asarray(motor_inertia, dtype=float),
                   name=name or path.stem, source=str(path))

    @classmethod
    def from_example_robot_data(cls, relative_urdf: str, stiffness: Sequence[float] | float,
                                motor_inertia: Sequence[float] | float,
                                **kwargs: object) -> "Robot":
        """Load ``relative_urdf`` (e.g. ``"panda_description/urdf/panda.urdf"``) from the
        ``example-robot-data`` package."""
        return cls.from_urdf(example_robot_data_dir() / relative_urdf, stiffness,
                             motor_inertia, **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of (elastic) joints."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> list[str]:
        return [str(nm) for nm in list(self.model.names)[1:]]

    @property
    def prismatic(self) -> tuple[bool, ...]:
        """Per joint: whether it is prismatic (its angles are then metres, its torques
        newtons), else revolute."""
        return tuple("P" in j.shortname().replace("JointModel", "")
                     for j in list(self.model.joints)[1:])

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """URDF joint position limits (lower, upper), rad."""
        return (np.array(self.model.lowerPositionLimit, dtype=float),
                np.array(self.model.upperPositionLimit, dtype=float))

    @property
    def gravity(self) -> np.ndarray:
        return np.array(self.model.gravity.linear, dtype=float)

    def pool(self, size: int = 1) -> pin.ModelPool:
        """A cached Pinocchio model pool for batched algorithms."""
        key = int(size)
        if key not in self._pool_cache:
            self._pool_cache[key] = pin.ModelPool(self.model, key)
        return self._pool_cache[key]

    # ------------------------------------------------------------------ dynamics helpers
    def rnea_batch(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Inverse dynamics ``M(q) a + C(q, v) v + G(q)`` for a batch, arrays (batch, n)."""
        q = np.ascontiguousarray(np.asarray(q, dtype=float).T)
        v = np.ascontiguousarray(np.asarray(v, dtype=float).T)
        a = np.ascontiguousarray(np.asarray(a, dtype=float).T)
        out = np.asarray(pin.rneaInParallel(1, self.pool(1), q, v, a))
        return out.reshape(self.n, -1).T

    def static_elastic_torque(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque ``G(q)`` for configurations ``q`` (batch, n): the elastic torque at rest."""
        q = np.atleast_2d(q)
        zero = np.zeros_like(q)
        return self.rnea_batch(q, zero, zero)

    def summary(self) -> str:
        lines = [f"robot {self.name}: {self.n} elastic joints, gravity {self.gravity.tolist()}"]
        lo, hi = self.position_limits
        for i, nm in enumerate(self.joint_names):
            spring = self.springs[i]
            what = (f"K = {self.stiffness[i]:g} N*m/rad" if spring.is_linear
                    else f"spring {spring.describe()}")
            per = " per motor" if spring.motors == 2 else ""
            lines.append(f"  {nm:>14s}: {what}, "
                         f"B = {self.motor_inertia[i]:g} kg*m^2{per}, "
                         f"limits [{lo[i]:.4g}, {hi[i]:.4g}] rad")
        return "\n".join(lines)


def _lock(model: pin.Model, locked: Sequence[str],
          reference: Sequence[float] | None) -> pin.Model:
    if not locked:
        return model
    ids = []
    for nm in locked:
        if not model.existJointName(nm):
            raise RobotModelError("locked_joints", "no such joint in the URDF", joint=nm,
                                  value=[str(x) for x in list(model.names)[1:]])
        ids.append(model.getJointId(nm))
    q_ref = pin.neutral(model) if reference is None else np.asarray(reference, dtype=float)
    if q_ref.shape != (model.nq,):
        raise InvalidInputError("reference_configuration", f"expected {model.nq} values",
                                value=np.asarray(reference).tolist())
    return pin.buildReducedModel(model, ids, q_ref)
