"""Case files (TOML): robot, path, bounds, plan options and outputs.

A case file is parsed with :mod:`tomllib` and validated by a pydantic schema (every table
forbids unknown keys; the ``[plan]`` table is generated from :class:`~flextopp.PlanOptions`
and the ``[bounds]`` table from :class:`~flextopp.Bounds`, so that neither can drift from the
library).  The result is a typed, frozen :class:`CaseFile`.  Every problem, from an unreadable
file to a ragged array, is an :class:`~flextopp.errors.InvalidInputError` that names the
dotted key, the joint where there is one, the value and the line in the file.  The examples
are in ``examples/*.toml``; the keys are described in the README's "Command line" section.

Tables and keys::

    [robot]   builtin = "qb-2dof"                      (one of the built-in robots), or
              urdf = "arm.urdf"  (relative to the case file's folder), stiffness, motor_inertia,
              locked_joints, gravity, name; with either: stiffness_scale, motor_inertia_scale
              (a number or one per joint, > 0, multiplying K and B)
    [robot.spring]  law = "linear" | "polynomial" | "sinh" | "qbmove" | "vsa" | "pair" |
              "table" and its parameters (vsa: the qbmove's pair with its two motors), for
              every joint; or [robot.spring.<joint>] tables, one per joint
              named (the others keep their linear K): :func:`flextopp.model.springs.
              spring_from_spec`; a joint's spring replaces its ``stiffness``
    [path]    type = "builtin" (the built-in robot's path; the default)
              type = "straight":  start, end
              type = "spline" (or "waypoints"):  waypoints, degree
              type = "cartesian": frame, points, q_init, axes, degree
    [bounds]  <quantity> = number | [one per joint] | {lower, upper, s (or s_table)}
    [plan]    method ("r", "ic", "ed"), extra, and every field of PlanOptions
    [output]  rate (Hz, > 0), csv, npz, json, yaml, plot, bag (NAME.mcap or NAME.db3: the
              rosbag2 folder NAME), goal (a FollowJointTrajectory goal, YAML),
              motor_suffix (ROS motor names, default "_motor"), ros1 (ROS 1's YAML fields),
              plot_x ("s" or "t": the figure's axis, path coordinate or time)
    [[cartesian]]  frame (of the URDF), speed (m/s, the norm of the frame origin's velocity),
              angular_speed (rad/s, norm), acceleration (m/s^2, per world axis: a number or
              three); any of the three, one table per frame (:class:`flextopp.Constraint`)
    [start], [end]  s_dot (>= 0), s_ddot, s_dddot: the boundary states of the plan in the
              path coordinate (rest when absent; :class:`~flextopp.PathState`)
    [sweep]   dotted case keys -> lists of values, mode ("product" or "zip"): read by
              :mod:`flextopp.app.sweep` for ``flextopp batch``; a plain load plans the base case
"""

from __future__ import annotations

import difflib
import json
import re
import tomllib
from contextlib import contextmanager
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path as FsPath
from typing import (TYPE_CHECKING, Annotated, Any, Callable, Iterator, Literal, Mapping,
                    MutableMapping, Sequence, Union, cast, get_type_hints)

import numpy as np
from pydantic import (AfterValidator, AliasChoices, BaseModel, BeforeValidator, ConfigDict,
                      Discriminator, Field, PlainValidator, Tag, ValidationError, create_model)
from pydantic_core import ErrorDetails, PydanticCustomError

from ..cases import BUILTIN_NAMES, BuiltinCase, load_case
from ..core.constraints import Bound, Bounds, Method
from ..core.path_constraints import Constraint as PathConstraint
from ..core.quantities import Quantity
from ..errors import InvalidInputError
from ..model.robot import Robot, check_joint_vector
from ..model.springs import LinearSpring, Spring, spring_from_spec
from .tomllines import KeyPath, key_lines, line_of
from ..options import PlanOptions
from ..path import CartesianPath, Path, SplinePath, StraightPath
from ..path.states import PathState

__all__ = ["CaseFile", "Output", "CaseSpec", "load_case_file", "load_case_text", "parse_spec",
           "parse_data", "read_case_data", "build_case", "key_lines", "PLAN_KEYS",
           "OUTPUT_KEYS", "RobotCache", "robot_key"]

#: built robots by :func:`robot_key` (with the built-in case they come from); the caller
#: owns the mapping and its size policy (see :mod:`flextopp.app.batch`)
RobotCache = MutableMapping[str, tuple[Robot, Union[BuiltinCase, None]]]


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


class _Abbreviated:
    """A long value shown by the start of its repr in an error message."""

    def __init__(self, value: object, width: int = 80) -> None:
        self.value = value
        self.text = repr(value)[:width - 4] + " ..."

    def __repr__(self) -> str:
        return self.text


def _shown(value: object, width: int = 80) -> object:
    return value if len(repr(value)) <= width else _Abbreviated(value, width)


def _field_at(key: str, line: int | None) -> str:
    return key + (f" (line {line})" if line is not None else "")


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
class _Table(BaseModel):
    """A TOML table: unknown keys are errors; TOML's own types, no coercion."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


# ---- robot
class BuiltinRobotSpec(_Table):
    builtin: BuiltinName
    stiffness_scale: Scale | None = None        #: K of the built-in robot times this
    motor_inertia_scale: Scale | None = None    #: B of the built-in robot times this
    spring: dict[str, Any] | None = None        #: the joints' springs (see the docstring)


class UrdfRobotSpec(_Table):
    urdf: FileName
    stiffness: PerJoint
    motor_inertia: PerJoint
    locked_joints: list[str] = Field(default_factory=list)
    gravity: Vector | None = None
    name: str | None = None
    stiffness_scale: Scale | None = None
    motor_inertia_scale: Scale | None = None
    spring: dict[str, Any] | None = None


def _robot_tag(v: object) -> str | None:
    if isinstance(v, dict):
        if "builtin" in v:
            return "<builtin>"
        if "urdf" in v:
            return "<urdf>"
    return None


RobotSpec = Annotated[Union[Annotated[BuiltinRobotSpec, Tag("<builtin>")],
                            Annotated[UrdfRobotSpec, Tag("<urdf>")]],
                      Discriminator(_robot_tag)]


# ---- path
class BuiltinPathSpec(_Table):
    type: Literal["builtin"] = "builtin"


class StraightPathSpec(_Table):
    type: Literal["straight"]
    start: PerJoint
    end: PerJoint


class SplinePathSpec(_Table):
    type: Literal["spline", "waypoints"]
    waypoints: Matrix
    degree: int = 7


class CartesianPathSpec(_Table):
    type: Literal["cartesian"]
    frame: str
    points: Matrix
    q_init: Vector | None = None
    axes: list[int] = Field(default_factory=lambda: [0, 1, 2])
    degree: int = 7


_PATH_MODELS: dict[str, type[_Table]] = {
    "builtin": BuiltinPathSpec, "straight": StraightPathSpec, "spline": SplinePathSpec,
    "waypoints": SplinePathSpec, "cartesian": CartesianPathSpec}
PATH_TYPES = tuple(_PATH_MODELS)


def _path_tag(v: object) -> str | None:
    if not isinstance(v, dict):
        return None
    kind = v.get("type", "builtin")
    if isinstance(kind, str) and kind in _PATH_MODELS:
        return f"<{_PATH_MODELS[kind].__name__}>"
    return "<unknown>"


PathSpec = Annotated[Union[Annotated[BuiltinPathSpec, Tag("<BuiltinPathSpec>")],
                           Annotated[StraightPathSpec, Tag("<StraightPathSpec>")],
                           Annotated[SplinePathSpec, Tag("<SplinePathSpec>")],
                           Annotated[CartesianPathSpec, Tag("<CartesianPathSpec>")]],
                     Discriminator(_path_tag)]


# ---- bounds
class BoundTableSpec(_Table):
    lower: BoundValues
    upper: BoundValues
    s_table: Vector | None = Field(default=None, validation_alias=AliasChoices("s", "s_table"))


def _bound_tag(v: object) -> str:
    return "<table>" if isinstance(v, dict) else "<symmetric>"


BoundSpec = Annotated[Union[Annotated[BoundTableSpec, Tag("<table>")],
                            Annotated[Symmetric, Tag("<symmetric>")]],
                      Discriminator(_bound_tag)]


# ---- plan
class _PlanBase(_Table):
    """``method`` and ``extra`` of :func:`flextopp.plan`; the other keys are generated from
    :class:`~flextopp.PlanOptions` (see :func:`_plan_option_fields`)."""

    method: MethodName = "ed"
    extra: list[QuantityName] = Field(default_factory=list)


#: case-file types of the PlanOptions fields whose Python annotation is too loose for a file
_PLAN_TYPES: dict[str, object] = {"solver": SolverName, "ipopt": dict[str, IpoptValue]}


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


class OutputSpec(_Table):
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


class CartesianSpec(_Table):
    """A Cartesian bound on a frame of the URDF: its speed (norm), angular speed (norm) and
    acceleration (per world axis: one number or three), each optional."""

    frame: str = Field(min_length=1)
    speed: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    angular_speed: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    acceleration: float | list[float] | None = None


class StateSpec(_Table):
    """A boundary state: ṡ (>= 0) and, where the bounds need them, s̈ and s⃛."""

    s_dot: float = Field(default=0.0, ge=0, allow_inf_nan=False)
    s_ddot: float = Field(default=0.0, allow_inf_nan=False)
    s_dddot: float = Field(default=0.0, allow_inf_nan=False)


if TYPE_CHECKING:
    PlanSpec = _PlanBase
    BoundsSpec = _Table
else:
    PlanSpec = create_model("PlanSpec", __base__=_PlanBase, **_plan_option_fields())
    BoundsSpec = create_model("BoundsSpec", __base__=_Table,
                              **{f.name: (Union[BoundSpec, None], None) for f in fields(Bounds)})


class CaseSpec(_Table):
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


def _keys(model: type[BaseModel]) -> list[str]:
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
PLAN_KEYS = tuple(_keys(PlanSpec))
OUTPUT_KEYS = tuple(_keys(OutputSpec))

_TABLES: dict[str, tuple[type[BaseModel], ...]] = {
    "robot": (BuiltinRobotSpec, UrdfRobotSpec),
    "path": tuple(dict.fromkeys(_PATH_MODELS.values())),
    "bounds": (BoundsSpec,), "plan": (PlanSpec,), "output": (OutputSpec,),
    "start": (StateSpec,), "end": (StateSpec,)}

#: keys whose array index is a joint
_PER_JOINT_KEYS = {("robot", "stiffness"), ("robot", "motor_inertia"),
                   ("robot", "stiffness_scale"), ("robot", "motor_inertia_scale"),
                   ("path", "start"),
                   ("path", "end"), ("path", "q_init"), ("path", "waypoints")}


# =============================================================================== errors
_TYPE_WORDS = {"int_type": "int", "int_parsing": "int", "int_from_float": "int",
               "float_type": "float (a number)", "float_parsing": "float (a number)",
               "bool_type": "bool (true or false)", "bool_parsing": "bool (true or false)",
               "string_type": "str", "list_type": "array", "tuple_type": "array",
               "dict_type": "table", "model_type": "table", "model_attributes_type": "table"}


def _data_path(loc: Sequence[str | int], data: object, keep_last: bool) -> tuple[KeyPath,
                                                                                   object]:
    """The path of a pydantic error location in the parsed TOML (union tags dropped) and
    the value there; with ``keep_last`` a final key absent from the data (a missing key) is
    kept."""
    node: object = data
    out: list[str | int] = []
    for i, e in enumerate(loc):
        if isinstance(node, dict) and isinstance(e, str) and e in node:
            node = node[e]
            out.append(e)
        elif isinstance(node, list) and isinstance(e, int) and 0 <= e < len(node):
            node = node[e]
            out.append(e)
        elif keep_last and i == len(loc) - 1 and isinstance(e, str):
            out.append(e)
            node = None
    return tuple(out), node


def _table_models(table: tuple[str, ...], data: Mapping[str, Any]) -> list[type[BaseModel]]:
    """The schema model(s) of a table of this file: the one in use first."""
    if not table:
        return [CaseSpec]
    if len(table) == 2 and table[0] == "bounds":
        return [BoundTableSpec]
    if len(table) != 1 or table[0] not in _TABLES:
        return []
    models = list(_TABLES[table[0]])
    used: type[BaseModel] | None = None
    value = data.get(table[0])
    if table[0] == "robot":
        used = BuiltinRobotSpec if _robot_tag(value) == "<builtin>" else UrdfRobotSpec
    elif table[0] == "path" and isinstance(value, dict):
        kind = value.get("type", "builtin")
        used = _PATH_MODELS.get(kind) if isinstance(kind, str) else None
    if used is not None:
        models.remove(used)
        models.insert(0, used)
    return models


def _unknown_key(keys: tuple[str, ...], data: Mapping[str, Any]) -> str:
    key, table = keys[-1], keys[:-1]
    models = _table_models(table, data)
    allowed = _keys(models[0]) if models else []
    if key in allowed:                     # an alias given twice, e.g. s and s_table
        return "given twice (s and s_table are the same key)"
    if any(key in _keys(m) for m in models[1:]):
        if table == ("robot",):
            scale = (f"scale the built-in robot's with robot.{key}_scale, or "
                     if key in ("stiffness", "motor_inertia") else "")
            return (f"not used with robot.builtin ({scale}give robot.urdf with stiffness "
                    "and motor_inertia for a custom robot)")
        pth = data.get("path", {})
        kind = pth.get("type", "builtin")
        return f"not used with path.type = {kind!r}" + ("" if "type" in pth else
                                                          " (the default; set path.type)")
    near = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    if near:
        hint = f"did you mean {near[0]!r}? "
    elif table and key in _TABLES:
        hint = (f"did you mean the table [{key}] (keys after a [{table[0]}] header belong "
                f"to {table[0]})? ")
    else:
        elsewhere = [t for t, ms in _TABLES.items()
                     if (t,) != table and any(key in _keys(m) for m in ms)]
        hint = f"did you mean {elsewhere[0]}.{key}? " if elsewhere else ""
    return f"unknown key; {hint}allowed: {', '.join(allowed)}"


def _tag_message(keys: tuple[str, ...], value: object) -> str:
    if keys == ("robot",):
        if isinstance(value, dict):
            return (f"give robot.builtin (one of {', '.join(BUILTIN_NAMES)}) or robot.urdf "
                    "with stiffness and motor_inertia")
        return "expected table (robot.builtin or robot.urdf)"
    if keys == ("path", "type"):
        return f"unknown path type; use {', '.join(PATH_TYPES)}"
    return "expected table"


def _message(err: ErrorDetails, keys: tuple[str, ...], value: object,
             data: Mapping[str, Any]) -> str:
    typ = err["type"]
    ctx: Mapping[str, Any] = err.get("ctx") or {}
    if typ == "extra_forbidden":
        return _unknown_key(keys, data)
    if typ == "missing":
        if keys == ("robot",):
            return ("required: a [robot] table with builtin = (one of "
                    f"{', '.join(BUILTIN_NAMES)}) or urdf = ...")
        if keys[:1] == ("robot",):
            return "required with robot.urdf"
        if keys[:1] == ("path",):
            return f"required with path.type = {data['path'].get('type')!r}"
        if keys[:1] == ("bounds",):
            return "a table bound needs lower and upper"
        return "required"
    if typ in ("union_tag_invalid", "union_tag_not_found"):
        return _tag_message(keys, value)
    if typ == "literal_error":
        if keys == ("plan", "method"):
            return f"unknown method; use {', '.join(m.value for m in Method)}"
        if keys == ("plan", "solver"):
            return f"unknown solver; use {ctx.get('expected', '')}"
        return f"expected {ctx.get('expected', 'one of the listed values')}"
    if typ in _TYPE_WORDS:
        return f"expected {_TYPE_WORDS[typ]}"
    if typ == "greater_than":
        return f"must be > {ctx.get('gt')}"
    if typ == "greater_than_equal":
        return f"must be >= {ctx.get('ge')}"
    if typ == "finite_number":
        return "must be a finite number"
    if typ == "string_too_short":
        return "must not be empty"
    return str(err["msg"])


def _error_from(err: ErrorDetails, data: Mapping[str, Any],
                lines: Mapping[KeyPath, int]) -> tuple[int | None, InvalidInputError]:
    """(line, error) for one pydantic error."""
    typ = err["type"]
    ctx: Mapping[str, Any] = err.get("ctx") or {}
    path, value = _data_path(err["loc"], data, keep_last=typ == "missing")
    if typ == "union_tag_invalid" and isinstance(value, dict) and "type" in value:
        path, value = path + ("type",), value["type"]
    index = tuple(ctx.get("index", ()))
    for i in index:                             # an element of a numeric array
        value = value[i] if isinstance(value, list) and 0 <= i < len(value) else value
    full = path + index
    keys = tuple(p for p in full if isinstance(p, str))
    message = _message(err, keys, value, data)
    joint: str | None = None
    ints = [p for p in full if isinstance(p, int)]
    if ints and isinstance(full[-1], int) and ctx.get("leaf", True):
        if (keys[:1] == ("bounds",) and keys[-1] not in ("s", "s_table")
                or keys[:2] in _PER_JOINT_KEYS):
            joint = f"index {ints.pop()}"
            if ints:
                message = f"at row {', '.join(str(i) for i in ints)}: {message}"
        elif ints:
            message = f"at {''.join(f'[{i}]' for i in ints)}: {message}"
    line = line_of(lines, full)
    shown = None if typ == "missing" else _shown(value)
    return line, InvalidInputError(_field_at(".".join(keys) or "case", line), message,
                                   joint=joint, value=shown)


def _from_validation(exc: ValidationError, data: Mapping[str, Any],
                     lines: Mapping[KeyPath, int]) -> InvalidInputError:
    """The first problem in the file (by line) as a typed error."""
    found = [_error_from(e, data, lines) for e in exc.errors(include_url=False)]
    found.sort(key=lambda le: float("inf") if le[0] is None else le[0])
    return found[0][1]


def _relocated(exc: InvalidInputError, key: str, lines: Mapping[KeyPath, int]
               ) -> InvalidInputError:
    """``exc`` re-raised under case-file key ``key`` with its line (same error class)."""
    line = line_of(lines, tuple(int(k) if k.isdigit() else k for k in key.split(".")))
    try:
        return type(exc)(_field_at(key, line), exc.message, joint=exc.joint, value=exc.value)
    except TypeError:                                  # pragma: no cover - other signature
        return InvalidInputError(_field_at(key, line), exc.message, joint=exc.joint,
                                 value=exc.value)


@contextmanager
def _located(lines: Mapping[KeyPath, int], key_of: Callable[[str], str]) -> Iterator[None]:
    """Errors raised while building an object get the case-file key and line; ``key_of``
    maps the library's field name (e.g. ``"q_start"``) to the key (``"path.start"``)."""
    try:
        yield
    except InvalidInputError as exc:
        raise _relocated(exc, key_of(exc.field), lines) from None
    except ValueError as exc:                 # a numerical library's complaint
        raise _relocated(InvalidInputError("", str(exc)), key_of(""), lines) from None


# =============================================================================== reading
def _read_text(p: FsPath) -> str:
    """The file's text, or a typed error for a folder, a missing, unreadable or non-UTF-8
    file."""
    if p.is_dir():
        raise InvalidInputError("case", "is a folder, not a case file", value=str(p))
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InvalidInputError("case", "file not found", value=str(p)) from None
    except PermissionError:
        raise InvalidInputError("case", "cannot read the file (permission denied)",
                                value=str(p)) from None
    except OSError as exc:
        raise InvalidInputError("case", f"cannot read the file: {exc.strerror or exc}",
                                value=str(p)) from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise InvalidInputError(_field_at("case", line), f"not UTF-8 text (byte "
                                f"0x{raw[exc.start]:02x})", value=str(p)) from None


_TOML_POSITION = re.compile(r"\s*\((?:at line (\d+), column \d+|at end of document)\)\s*$")


def _toml(text: str, source: str | None) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise InvalidInputError("case", "arrays or tables nested too deeply",
                                value=source) from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = _TOML_POSITION.search(msg)
        line = None
        if m:
            msg = msg[:m.start()]
            line = int(m.group(1)) if m.group(1) else text.count("\n") + 1
        raise InvalidInputError(_field_at("case", line), f"not valid TOML: {msg}",
                                value=source) from None


def parse_spec(text: str, *, source: str | None = None) -> CaseSpec:
    """Parse and validate a case file's text (nothing is built: no robot is loaded)."""
    return parse_data(_toml(text, source), text=text, source=source)


def parse_data(data: Mapping[str, Any], *, text: str = "",
               source: str | None = None) -> CaseSpec:
    """Validate a case file's content (a parsed TOML table; nothing is built); ``text``, the
    file's text if there is one, gives the lines of errors."""
    try:
        return CaseSpec.model_validate(data)
    except ValidationError as exc:
        raise _from_validation(exc, data, key_lines(text)) from None
    except RecursionError:
        raise InvalidInputError("case", "arrays nested too deeply", value=source) from None


def read_case_data(path: str | FsPath) -> tuple[dict[str, Any], str]:
    """A case file's parsed content and its text (read and parsed, not validated)."""
    p = FsPath(path)
    text = _read_text(p)
    return _toml(text, str(p)), text


# =============================================================================== building
def _plain(v: object) -> object:
    """JSON-able form of a spec value (arrays as lists)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def robot_key(spec: BuiltinRobotSpec | UrdfRobotSpec, base_dir: str | FsPath = ".") -> str:
    """A canonical text of the robot a ``[robot]`` table builds (the URDF resolved against
    ``base_dir``): equal keys, equal robots."""
    d = cast(dict[str, Any], _plain(spec.model_dump()))
    if isinstance(spec, UrdfRobotSpec):
        urdf = FsPath(spec.urdf)
        d["urdf"] = str((urdf if urdf.is_absolute() else FsPath(base_dir) / urdf).resolve())
    return json.dumps(d, sort_keys=True)


def _scaled(robot: Robot, spec: BuiltinRobotSpec | UrdfRobotSpec,
            lines: Mapping[KeyPath, int]) -> Robot:
    """``robot`` with K and B multiplied by ``robot.stiffness_scale`` and
    ``robot.motor_inertia_scale`` (a number or one per joint)."""
    k, b = spec.stiffness_scale, spec.motor_inertia_scale
    if k is None and b is None:
        return robot
    names = robot.joint_names
    with _located(lines, lambda f: f"robot.{f}"):
        ks = check_joint_vector("stiffness_scale", 1.0 if k is None else k, names,
                                positive=True)
        bs = check_joint_vector("motor_inertia_scale", 1.0 if b is None else b, names,
                                positive=True)
    if not robot.linear_springs:
        robot = robot.with_springs([s.scaled(float(f)) for s, f in zip(robot.springs, ks)])
        return replace(robot, motor_inertia=robot.motor_inertia * bs, _pool_cache={})
    return replace(robot, stiffness=robot.stiffness * ks,
                   motor_inertia=robot.motor_inertia * bs, _pool_cache={})


def _with_springs(robot: Robot, spec: BuiltinRobotSpec | UrdfRobotSpec,
                  lines: Mapping[KeyPath, int]) -> Robot:
    """``robot`` with the springs of ``[robot.spring]``: one table with ``law`` for every
    joint, or one table per joint named."""
    table = spec.spring
    if table is None:
        return robot
    names = robot.joint_names
    if "law" in table:
        with _located(lines, lambda f: f or "robot.spring"):
            return robot.with_springs(spring_from_spec(dict(table)))    # every joint
    with _located(lines, lambda f: f or "robot.spring"):
        for key, val in table.items():
            if key not in names:
                near = difflib.get_close_matches(str(key), names, n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                raise InvalidInputError("robot.spring", f"give law = ... for every joint, "
                                        f"or a table per joint; {key!r} is no joint of the "
                                        f"robot; {hint}joints: {names}", value=key)
            if not isinstance(val, dict):
                raise InvalidInputError("robot.spring", "expected a table (law = ...)",
                                        joint=key, value=val)
    springs: list[Spring] = []
    for nm, k in zip(names, robot.stiffness):
        if nm not in table:
            springs.append(LinearSpring(float(k)))      # a joint not named keeps its K
            continue

        def key_of(f: str, nm: str = nm) -> str:
            return (f or "robot.spring").replace("robot.spring", f"robot.spring.{nm}", 1)
        with _located(lines, key_of):
            springs.append(spring_from_spec(dict(table[nm]), joint=nm))
    return robot.with_springs(springs)


def _build_robot(spec: BuiltinRobotSpec | UrdfRobotSpec, base_dir: FsPath,
                 lines: Mapping[KeyPath, int],
                 robots: RobotCache | None = None) -> tuple[Robot, BuiltinCase | None]:
    key = robot_key(spec, base_dir) if robots is not None else ""
    # one look-up (``in`` then ``[]`` could miss an entry another thread evicts between)
    hit = robots.get(key) if robots is not None else None
    if hit is not None:
        return hit
    built: tuple[Robot, BuiltinCase | None]
    if isinstance(spec, BuiltinRobotSpec):
        with _located(lines, lambda f: "robot.builtin"):
            case = load_case(spec.builtin)
        built = _scaled(_with_springs(case.robot, spec, lines), spec, lines), case
    else:
        urdf = FsPath(spec.urdf)
        if not urdf.is_absolute():
            urdf = base_dir / urdf
        with _located(lines, lambda f: "robot" if f in ("robot", "") else f"robot.{f}"):
            robot = Robot.from_urdf(urdf, spec.stiffness.tolist(), spec.motor_inertia.tolist(),
                                    locked_joints=tuple(spec.locked_joints),
                                    gravity=None if spec.gravity is None
                                    else spec.gravity.tolist(), name=spec.name)
        built = _scaled(_with_springs(robot, spec, lines), spec, lines), None
    if robots is not None:
        robots[key] = built
    return built


_PATH_KEYS = {"q_start": "start", "q_end": "end"}


def _build_path(spec: _Table, robot: Robot, case: BuiltinCase | None,
                lines: Mapping[KeyPath, int]) -> Path:
    def key_of(f: str) -> str:
        if not f:
            return "path"
        name = _PATH_KEYS.get(f, f)
        if isinstance(spec, CartesianPathSpec) and name == "waypoints":
            name = "points"              # the IK solutions, splined
        return f"path.{name}"

    path: Path
    with _located(lines, key_of):
        if isinstance(spec, StraightPathSpec):
            path = StraightPath(spec.start, spec.end)
            first = "start"
        elif isinstance(spec, SplinePathSpec):
            path = SplinePath(spec.waypoints, degree=spec.degree)
            first = "waypoints"
        elif isinstance(spec, CartesianPathSpec):
            return CartesianPath(robot, spec.frame, points=spec.points,
                                 q_init=None if spec.q_init is None else spec.q_init.tolist(),
                                 axes=tuple(spec.axes), degree=spec.degree)
        else:
            if case is None:
                raise InvalidInputError("type", "a builtin path needs a builtin robot; give "
                                        "path.type = 'straight', 'spline' or 'cartesian'",
                                        value="builtin")
            return case.path
    if path.n != robot.n:
        raise _relocated(InvalidInputError("", f"the path has {path.n} joints, the robot "
                                           f"{robot.n} ({', '.join(robot.joint_names)})"),
                         f"path.{first}", lines)
    return path


def _build_bounds(spec: _Table, robot: Robot, case: BuiltinCase | None,
                  lines: Mapping[KeyPath, int]) -> Bounds:
    """The file's bounds over the built-in case's defaults (when the robot is built in)."""
    kw: dict[str, Bound | None] = {} if case is None else {
        f.name: getattr(case.bounds, f.name) for f in fields(Bounds)}
    for f in fields(Bounds):
        if f.name not in spec.model_fields_set:
            continue
        v = getattr(spec, f.name)
        key = f"bounds.{f.name}"
        if isinstance(v, BoundTableSpec):
            with _located(lines, lambda k: k or key):
                kw[f.name] = Bound(lower=v.lower, upper=v.upper,
                                   s_table=v.s_table).validated(key, robot.joint_names)
            continue
        with _located(lines, lambda k: key):     # symmetric: the user wrote one value
            kw[f.name] = _symmetric_bound(key, v, robot.joint_names)
    return Bounds(**kw)


def _symmetric_bound(key: str, v: np.ndarray, names: Sequence[str]) -> Bound:
    if v.ndim == 1 and v.shape != (len(names),):
        raise InvalidInputError(key, f"expected {len(names)} values (one per joint "
                                f"{', '.join(names)})", value=v.tolist())
    for j, x in enumerate(np.broadcast_to(v, (len(names),))):
        if np.isfinite(x) and not x > 0:
            raise InvalidInputError(key, "a symmetric bound [-x, x] needs x > 0",
                                    joint=names[j], value=float(x))
    return Bound.symmetric(v).validated(key, names)


def _build_options(spec: _PlanBase, lines: Mapping[KeyPath, int]) -> PlanOptions:
    options = PlanOptions(**{f.name: getattr(spec, f.name) for f in fields(PlanOptions)})
    with _located(lines, lambda k: f"plan.{k}" if k else "plan"):
        return options.validated()


def build_case(spec: CaseSpec, *, text: str = "", base_dir: str | FsPath = ".",
               source: FsPath | None = None, robots: RobotCache | None = None) -> CaseFile:
    """Robot, path, bounds and options from a validated spec; ``text`` (the case file's
    text) gives the lines of errors found here, ``base_dir`` the folder of a relative URDF;
    ``robots``, if given, is looked up (by :func:`robot_key`) before a robot is built and
    receives the robots built here.
    """
    lines = key_lines(text)
    robot, case = _build_robot(spec.robot, FsPath(base_dir), lines, robots)
    path = _build_path(spec.path, robot, case, lines)
    bounds = _build_bounds(spec.bounds, robot, case, lines)
    options = _build_options(spec.plan, lines)
    out = spec.output
    output = Output(rate=float(out.rate), csv=out.csv, npz=out.npz, json=out.json_file,
                    yaml=out.yaml, plot=out.plot, bag=out.bag, goal=out.goal,
                    motor_suffix=out.motor_suffix, ros1=out.ros1, plot_x=out.plot_x)
    states: dict[str, PathState] = {}
    for which in ("start", "end"):
        st = getattr(spec, which)
        if st is None:
            continue

        def key_of(k: str, w: str = which) -> str:
            return k if k.startswith(w) else w

        with _located(lines, key_of):
            states[which] = PathState(float(st.s_dot), float(st.s_ddot),
                                      float(st.s_dddot)).validated(which)
    return CaseFile(robot=robot, path=path, bounds=bounds, method=Method.parse(spec.plan.method),
                    options=options, extra=tuple(Quantity(q) for q in spec.plan.extra),
                    output=output, source=source, start=states.get("start"),
                    end=states.get("end"),
                    constraints=_build_cartesian(spec.cartesian, robot, lines))


def _build_cartesian(specs: list[CartesianSpec], robot: Robot,
                     lines: Mapping[KeyPath, int]) -> tuple[PathConstraint, ...]:
    """The [[cartesian]] tables as constraints, each frame checked against the URDF."""
    out: list[PathConstraint] = []
    for i, cs in enumerate(specs):
        made = []
        for what, make in (("speed", PathConstraint.cartesian_speed),
                           ("angular_speed", PathConstraint.cartesian_angular_speed),
                           ("acceleration", PathConstraint.cartesian_acceleration)):
            value = getattr(cs, what)
            if value is None:
                continue
            key = f"cartesian.{i}.{what}"

            def key_of(k: str, key: str = key, i: int = i) -> str:
                return f"cartesian.{i}.frame" if k.endswith(".frame") else key

            with _located(lines, key_of):
                made.append(make(cs.frame, value).validated(robot, [c.name for c in out]))
            out.append(made[-1])
        if not made:
            def table(k: str, i: int = i) -> str:
                return f"cartesian.{i}"

            with _located(lines, table):
                raise InvalidInputError("cartesian", "a [[cartesian]] table needs speed, "
                                        "angular_speed or acceleration", value=cs.frame)
    return tuple(out)


def load_case_text(text: str, *, base_dir: str | FsPath = ".",
                   source: FsPath | None = None) -> CaseFile:
    """A case from TOML text (a relative URDF is read from ``base_dir``)."""
    spec = parse_spec(text, source=None if source is None else str(source))
    return build_case(spec, text=text, base_dir=base_dir, source=source)


def load_case_file(path: str | FsPath) -> CaseFile:
    """Read, validate and build a TOML case file (see ``examples/*.toml``)."""
    p = FsPath(path)
    return load_case_text(_read_text(p), base_dir=p.parent, source=p)
