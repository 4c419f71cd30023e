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
              "table" and its parameters (vsa: the qbmove's pair with its two motors; its
              preset a number or {s = [...], p = [...]} along the path), for every joint; or [robot.spring.<joint>] tables, one per joint
              named (the others keep their linear K): :func:`flextopp.model.spring_specs.
              spring_from_spec`; a joint's spring replaces its ``stiffness``
    [path]    type = "builtin" (the built-in robot's path; the default)
              type = "straight":  start, end
              type = "spline" (or "waypoints"):  waypoints, degree
              type = "cartesian": frame, points, q_init, axes, degree
    [bounds]  <quantity> = number | [one per joint] | {lower, upper, s (or s_table)}
    [plan]    method ("r", "ic", "ed"), extra, and every field of PlanOptions (preset =
              "planned", preset_bounds = [lo, hi], preset_rate: the pairs' preset planned)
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
from dataclasses import fields, replace
from pathlib import Path as FsPath
from typing import Any, Mapping, MutableMapping, Sequence, Union, cast

import numpy as np
from pydantic import ValidationError

from ..cases import BuiltinCase, load_case
from ..core.constraints import Bound, Bounds, Method
from ..core.path_constraints import Constraint as PathConstraint
from ..core.quantities import Quantity
from ..errors import InvalidInputError
from ..model.robot import Robot, check_joint_vector
from ..model.spring_specs import spring_from_spec
from ..model.springs import LinearSpring, Spring
from .tomllines import KeyPath, key_lines
from ..options import PlanOptions
from ..path import CartesianPath, Path, SplinePath, StraightPath
from ..path.states import PathState
from .case_errors import field_at, from_validation, located, relocated
from .schema import (OUTPUT_KEYS, PLAN_KEYS, BoundTableSpec, BuiltinRobotSpec, CartesianPathSpec,
                     CartesianSpec, CaseSpec, PlanBase, SplinePathSpec, StraightPathSpec, Table,
                     UrdfRobotSpec)
from .case import CaseFile, Output

__all__ = ["CaseFile", "Output", "CaseSpec", "load_case_file", "load_case_text", "parse_spec",
           "parse_data", "read_case_data", "build_case", "key_lines", "PLAN_KEYS",
           "OUTPUT_KEYS", "RobotCache", "robot_key"]

#: built robots by :func:`robot_key` (with the built-in case they come from); the caller
#: owns the mapping and its size policy (see :mod:`flextopp.app.batch`)
RobotCache = MutableMapping[str, tuple[Robot, Union[BuiltinCase, None]]]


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
        raise InvalidInputError(field_at("case", line), f"not UTF-8 text (byte "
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
        raise InvalidInputError(field_at("case", line), f"not valid TOML: {msg}",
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
        raise from_validation(exc, data, key_lines(text)) from None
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
    with located(lines, lambda f: f"robot.{f}"):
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
        with located(lines, lambda f: f or "robot.spring"):
            return robot.with_springs(spring_from_spec(dict(table)))    # every joint
    with located(lines, lambda f: f or "robot.spring"):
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
        with located(lines, key_of):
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
        with located(lines, lambda f: "robot.builtin"):
            case = load_case(spec.builtin)
        built = _scaled(_with_springs(case.robot, spec, lines), spec, lines), case
    else:
        urdf = FsPath(spec.urdf)
        if not urdf.is_absolute():
            urdf = base_dir / urdf
        with located(lines, lambda f: "robot" if f in ("robot", "") else f"robot.{f}"):
            robot = Robot.from_urdf(urdf, spec.stiffness.tolist(), spec.motor_inertia.tolist(),
                                    locked_joints=tuple(spec.locked_joints),
                                    gravity=None if spec.gravity is None
                                    else spec.gravity.tolist(), name=spec.name)
        built = _scaled(_with_springs(robot, spec, lines), spec, lines), None
    if robots is not None:
        robots[key] = built
    return built


_PATH_KEYS = {"q_start": "start", "q_end": "end"}


def _build_path(spec: Table, robot: Robot, case: BuiltinCase | None,
                lines: Mapping[KeyPath, int]) -> Path:
    def key_of(f: str) -> str:
        if not f:
            return "path"
        name = _PATH_KEYS.get(f, f)
        if isinstance(spec, CartesianPathSpec) and name == "waypoints":
            name = "points"              # the IK solutions, splined
        return f"path.{name}"

    path: Path
    with located(lines, key_of):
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
        raise relocated(InvalidInputError("", f"the path has {path.n} joints, the robot "
                                           f"{robot.n} ({', '.join(robot.joint_names)})"),
                         f"path.{first}", lines)
    return path


def _build_bounds(spec: Table, robot: Robot, case: BuiltinCase | None,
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
            with located(lines, lambda k: k or key):
                kw[f.name] = Bound(lower=v.lower, upper=v.upper,
                                   s_table=v.s_table).validated(key, robot.joint_names)
            continue
        with located(lines, lambda k: key):     # symmetric: the user wrote one value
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


def _build_options(spec: PlanBase, lines: Mapping[KeyPath, int]) -> PlanOptions:
    options = PlanOptions(**{f.name: getattr(spec, f.name) for f in fields(PlanOptions)})
    if options.preset_bounds is not None:         # (a file's array; the record's a tuple)
        lo, hi = options.preset_bounds
        options = replace(options, preset_bounds=(float(lo), float(hi)))
    with located(lines, lambda k: f"plan.{k}" if k else "plan"):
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

        with located(lines, key_of):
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

            with located(lines, key_of):
                made.append(make(cs.frame, value).validated(robot, [c.name for c in out]))
            out.append(made[-1])
        if not made:
            def table(k: str, i: int = i) -> str:
                return f"cartesian.{i}"

            with located(lines, table):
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
