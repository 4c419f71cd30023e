"""The case file's schema: pydantic models of its tables (``[robot]``, ``[path]``,
``[bounds]``, ``[plan]``, ``[output]``, ``[[cartesian]]``, ``[start]``/``[end]``) and their
value types, validated before anything is built (:mod:`flextopp.app.casefile` builds them,
:mod:`flextopp.app.case_errors` words pydantic's errors)."""

from __future__ import annotations

import difflib
from dataclasses import MISSING, fields
from typing import (TYPE_CHECKING, Annotated, Any, Callable, Literal, Union, cast,
                    get_type_hints)

import numpy as np
from pydantic import (AfterValidator, AliasChoices, BaseModel, BeforeValidator, ConfigDict,
                      Discriminator, Field, PlainValidator, Tag, create_model)
from pydantic_core import PydanticCustomError

from ..cases import BUILTIN_NAMES
from ..core.constraints import Bounds
from ..core.quantities import Quantity
from ..options import PlanOptions

__all__ = ["CaseSpec", "Table", "PlanBase", "PLAN_KEYS", "OUTPUT_KEYS", "TABLES",
           "PER_JOINT_KEYS", "PATH_MODELS", "PATH_TYPES", "keys_of", "robot_tag"]


# =============================================================================== value types
def _describe(shape: tuple[int, ...]) -> str:
    if not shape:
        return "a number"
    if len(shape) == 1:
        return f"{shape[0]} value" + ("" if shape[0] == 1 else "s")
    return "x".join(str(s) for s in shape) + " array"


def _shape(v: object, index: tuple[int, ...]) -> tuple[int, ...]:
    """Shape of a nested list of numbers; raises for non-numbers and ragged arrays (with the
    index of the offending element in the error's context)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, list)):
        raise PydanticCustomError("numbers", "expected numbers", {"index": index, "leaf": True})
    if not isinstance(v, list):
        return ()
    shapes = [_shape(x, index + (i,)) for i, x in enumerate(v)]
    for i, s in enumerate(shapes[1:], 1):
        if s != shapes[0]:
            what = "row" if shapes[0] else "item"
            raise PydanticCustomError(
                "ragged_array", f"ragged array: {what} {i} has {_describe(s)}, {what} 0 has "
                f"{_describe(shapes[0])}", {"index": index + (i,), "leaf": False})
    return (len(v),) + (shapes[0] if shapes else ())


def _numeric(v: object, ndims: tuple[int, ...], what: str) -> np.ndarray:
    shape = _shape(v, ())
    if len(shape) not in ndims:
        raise PydanticCustomError("array_shape", f"expected {what}",
                                  {"index": (), "leaf": False})
    arr = np.asarray(v, dtype=float)
    arr.setflags(write=False)
    return arr


def _per_joint(v: object) -> np.ndarray:
    return _numeric(v, (0, 1), "a number or a list of numbers (one per joint)")


def _vector(v: object) -> np.ndarray:
    return _numeric(v, (1,), "a list of numbers")


def _matrix(v: object) -> np.ndarray:
    return _numeric(v, (2,), "a list of rows of numbers (points x joints)")


def _bound_values(v: object) -> np.ndarray:
    return _numeric(v, (0, 1, 2), "a number, one number per joint, or one row per s")


def _symmetric(v: object) -> np.ndarray:
    return _numeric(v, (0, 1), "a number, one number per joint, or a table with lower and "
                    "upper (and s for a bound tabulated in s)")


def _scale(v: object) -> np.ndarray:
    arr = _per_joint(v)
    for i, x in enumerate(arr.reshape(-1)):
        if not (np.isfinite(x) and x > 0):
            raise PydanticCustomError("scale", "a scale must be a finite number > 0",
                                      {"index": (i,) if arr.ndim else (), "leaf": True})
    return arr


def _ipopt_value(v: object) -> object:
    if isinstance(v, bool) or not isinstance(v, (str, int, float)):
        raise PydanticCustomError("ipopt_value", "an IPOPT option must be a number or a string")
    return v


def _lower(v: object) -> object:
    return v.lower() if isinstance(v, str) else v


def _builtin_name(v: str) -> str:
    if v not in BUILTIN_NAMES:
        raise PydanticCustomError("builtin_robot", f"unknown built-in robot; known: "
                                  f"{', '.join(BUILTIN_NAMES)}")
    return v


_QUANTITIES = tuple(q.value for q in Quantity)


def _quantity_name(v: str) -> str:
    if v not in _QUANTITIES:
        near = difflib.get_close_matches(v, _QUANTITIES, n=1)
        hint = f"did you mean {near[0]!r}? " if near else ""
        raise PydanticCustomError("quantity", f"unknown quantity; {hint}known: "
                                  f"{', '.join(_QUANTITIES)}")
    return v


PerJoint = Annotated[np.ndarray, PlainValidator(_per_joint)]
Scale = Annotated[np.ndarray, PlainValidator(_scale)]
Vector = Annotated[np.ndarray, PlainValidator(_vector)]
Matrix = Annotated[np.ndarray, PlainValidator(_matrix)]
BoundValues = Annotated[np.ndarray, PlainValidator(_bound_values)]
Symmetric = Annotated[np.ndarray, PlainValidator(_symmetric)]
IpoptValue = Annotated[object, PlainValidator(_ipopt_value)]
MethodName = Annotated[Literal["r", "ic", "ed", "bounds"], BeforeValidator(_lower)]
SolverName = Annotated[Literal["banded", "ipopt", "local", "global"], BeforeValidator(_lower)]
BuiltinName = Annotated[str, AfterValidator(_builtin_name)]
QuantityName = Annotated[str, AfterValidator(_quantity_name)]
FileName = Annotated[str, Field(min_length=1)]


# =============================================================================== the schema
class Table(BaseModel):
    """A TOML table: unknown keys are errors; TOML's own types, no coercion."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


# ---- robot
class BuiltinRobotSpec(Table):
    builtin: BuiltinName
    stiffness_scale: Scale | None = None        #: K of the built-in robot times this
    motor_inertia_scale: Scale | None = None    #: B of the built-in robot times this
    spring: dict[str, Any] | None = None        #: the joints' springs (see the docstring)


class UrdfRobotSpec(Table):
    urdf: FileName
    stiffness: PerJoint
    motor_inertia: PerJoint
    locked_joints: list[str] = Field(default_factory=list)
    gravity: Vector | None = None
    name: str | None = None
    stiffness_scale: Scale | None = None
    motor_inertia_scale: Scale | None = None
    spring: dict[str, Any] | None = None


def robot_tag(v: object) -> str | None:
    if isinstance(v, dict):
        if "builtin" in v:
            return "<builtin>"
        if "urdf" in v:
            return "<urdf>"
    return None


RobotSpec = Annotated[Union[Annotated[BuiltinRobotSpec, Tag("<builtin>")],
                            Annotated[UrdfRobotSpec, Tag("<urdf>")]],
                      Discriminator(robot_tag)]


# ---- path
class BuiltinPathSpec(Table):
    type: Literal["builtin"] = "builtin"


class StraightPathSpec(Table):
    type: Literal["straight"]
    start: PerJoint
    end: PerJoint


class SplinePathSpec(Table):
    type: Literal["spline", "waypoints"]
    waypoints: Matrix
    degree: int = 7


class CartesianPathSpec(Table):
    type: Literal["cartesian"]
    frame: str
    points: Matrix
    q_init: Vector | None = None
    axes: list[int] = Field(default_factory=lambda: [0, 1, 2])
    degree: int = 7


PATH_MODELS: dict[str, type[Table]] = {
    "builtin": BuiltinPathSpec, "straight": StraightPathSpec, "spline": SplinePathSpec,
    "waypoints": SplinePathSpec, "cartesian": CartesianPathSpec}
PATH_TYPES = tuple(PATH_MODELS)


def _path_tag(v: object) -> str | None:
    if not isinstance(v, dict):
        return None
    kind = v.get("type", "builtin")
    if isinstance(kind, str) and kind in PATH_MODELS:
        return f"<{PATH_MODELS[kind].__name__}>"
    return "<unknown>"


PathSpec = Annotated[Union[Annotated[BuiltinPathSpec, Tag("<BuiltinPathSpec>")],
                           Annotated[StraightPathSpec, Tag("<StraightPathSpec>")],
                           Annotated[SplinePathSpec, Tag("<SplinePathSpec>")],
                           Annotated[CartesianPathSpec, Tag("<CartesianPathSpec>")]],
                     Discriminator(_path_tag)]


# ---- bounds
class BoundTableSpec(Table):
    lower: BoundValues
    upper: BoundValues
    s_table: Vector | None = Field(default=None, validation_alias=AliasChoices("s", "s_table"))


def _bound_tag(v: object) -> str:
    return "<table>" if isinstance(v, dict) else "<symmetric>"


BoundSpec = Annotated[Union[Annotated[BoundTableSpec, Tag("<table>")],
                            Annotated[Symmetric, Tag("<symmetric>")]],
                      Discriminator(_bound_tag)]


# ---- plan
class PlanBase(Table):
    """``method`` and ``extra`` of :func:`flextopp.plan`; the other keys are generated from
    :class:`~flextopp.PlanOptions` (see :func:`_plan_option_fields`)."""

    method: MethodName = "ed"
    extra: list[QuantityName] = Field(default_factory=list)


#: case-file types of the PlanOptions fields whose Python annotation is too loose for a file
_PLAN_TYPES: dict[str, object] = {"solver": SolverName, "ipopt": dict[str, IpoptValue],
                                  "preset_bounds": Union[Annotated[list[float], Field(
                                      min_length=2, max_length=2)], None]}


def _plan_option_fields() -> dict[str, Any]:
    """One schema field per :class:`PlanOptions` field, with its type and default."""
    hints = get_type_hints(PlanOptions)
    out: dict[str, Any] = {}
    for f in fields(PlanOptions):
        tp = _PLAN_TYPES.get(f.name, hints[f.name])
        if f.default is not MISSING:
            out[f.name] = (tp, f.default)
        else:
            out[f.name] = (tp, Field(default_factory=cast(Callable[[], Any],
                                                          f.default_factory)))
    return out


class OutputSpec(Table):
    rate: float = Field(default=1000.0, gt=0, allow_inf_nan=False)
    csv: FileName | None = None
    npz: FileName | None = None
    json_file: FileName | None = Field(default=None, validation_alias="json")  # BaseModel has .json
    yaml: FileName | None = None
    plot: FileName | None = None
    bag: FileName | None = None
    goal: FileName | None = None
    motor_suffix: str = "_motor"
    ros1: bool = False
    plot_x: str = "s"


class CartesianSpec(Table):
    """A Cartesian bound on a frame of the URDF: its speed (norm), angular speed (norm) and
    acceleration (per world axis: one number or three), each optional."""

    frame: str = Field(min_length=1)
    speed: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    angular_speed: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    acceleration: float | list[float] | None = None


class StateSpec(Table):
    """A boundary state: ṡ (>= 0) and, where the bounds need them, s̈ and s⃛."""

    s_dot: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    s_ddot: float = Field(default=0.0, allow_inf_nan=False)
    s_dddot: float = Field(default=0.0, allow_inf_nan=False)


if TYPE_CHECKING:
    PlanSpec = PlanBase
    BoundsSpec = Table
else:
    PlanSpec = create_model("PlanSpec", __base__=PlanBase, **_plan_option_fields())
    BoundsSpec = create_model("BoundsSpec", __base__=Table,
                              **{f.name: (Union[BoundSpec, None], None) for f in fields(Bounds)})


class CaseSpec(Table):
    """The whole case file, validated but not yet built into robot, path and bounds."""

    robot: RobotSpec
    path: PathSpec = Field(default_factory=BuiltinPathSpec)
    bounds: BoundsSpec = Field(default_factory=BoundsSpec)
    plan: PlanSpec = Field(default_factory=PlanSpec)
    output: OutputSpec = OutputSpec()      # frozen: one shared default is safe
    start: StateSpec | None = None
    end: StateSpec | None = None
    #: [[cartesian]] tables: Cartesian bounds on frames of the URDF
    cartesian: list[CartesianSpec] = Field(default_factory=list)
    #: the sweep of ``flextopp batch`` (validated by :mod:`flextopp.app.sweep`, not here)
    sweep: dict[str, Any] | None = None


def keys_of(model: type[BaseModel]) -> list[str]:
    out: list[str] = []
    for name, info in model.model_fields.items():
        alias = info.validation_alias
        if isinstance(alias, AliasChoices):
            out.extend(str(c) for c in alias.choices)
        elif isinstance(alias, str):
            out.append(alias)
        else:
            out.append(name)
    return out


#: keys of the [plan] and [output] tables
PLAN_KEYS = tuple(keys_of(PlanSpec))
OUTPUT_KEYS = tuple(keys_of(OutputSpec))

TABLES: dict[str, tuple[type[BaseModel], ...]] = {
    "robot": (BuiltinRobotSpec, UrdfRobotSpec),
    "path": tuple(dict.fromkeys(PATH_MODELS.values())),
    "bounds": (BoundsSpec,), "plan": (PlanSpec,), "output": (OutputSpec,),
    "start": (StateSpec,), "end": (StateSpec,), "cartesian": (CartesianSpec,)}

#: keys whose array index is a joint
PER_JOINT_KEYS = {("robot", "stiffness"), ("robot", "motor_inertia"),
                   ("robot", "stiffness_scale"), ("robot", "motor_inertia_scale"),
                   ("path", "start"),
                   ("path", "end"), ("path", "q_init"), ("path", "waypoints")}


