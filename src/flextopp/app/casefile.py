"""Case files (TOML): robot, path, bounds, plan options and outputs, checked with errors that
name the key and its line."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ..cases import BUILTIN_NAMES, load_case
from ..core.constraints import Bound, Bounds, Method
from ..errors import InvalidInputError
from ..model.robot import Robot
from ..options import PlanOptions
from ..path import CartesianPath, SplinePath, StraightPath

__all__ = ["load_case_file"]


_CASE_KEYS = {"robot", "path", "bounds", "plan", "output"}
_ROBOT_KEYS = {"builtin", "urdf", "stiffness", "motor_inertia", "locked_joints", "gravity",
               "name"}
_PATH_KEYS = {"type", "waypoints", "start", "end", "degree", "frame", "points", "q_init",
              "axes"}
_PLAN_KEYS = {"method", "grid", "extra", "refinements", "ipopt", "solver", "bound",
              "time_limit", "gap"}
_OUTPUT_KEYS = {"rate", "csv", "npz", "json", "yaml", "plot"}


_TEXT: list[str] = []   # lines of the case file being read, for error messages


_HEADER = re.compile(r"^\[\s*([A-Za-z0-9_.\-]+)\s*\]$")
_KEY = re.compile(r"^([A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*')\s*=")


def _code_lines(lines: list[str]) -> list[str]:
    """The case file's lines with string contents blanked and comments removed, so that
    brackets, '#' and '=' inside strings or comments do not confuse :func:`_line_of`;
    multi-line strings become empty lines."""
    out, quote = [], None            # quote: the open delimiter of a multi-line string
    for line in lines:
        buf, i = [], 0
        while i < len(line):
            if quote is not None:
                if line.startswith(quote, i):
                    buf.append('""')
                    i += len(quote)
                    quote = None
                else:
                    i += 2 if line[i] == "\\" and quote.startswith('"') else 1
                continue
            ch = line[i]
            if ch == "#":
                break
            if line.startswith('"""', i) or line.startswith("'''", i):
                quote = line[i:i + 3]
                i += 3
            elif ch in "\"'":
                quote = ch
                i += 1
            else:
                buf.append(ch)
                i += 1
        if quote in ('"', "'"):       # a basic string cannot span lines (invalid TOML)
            quote = None
        out.append("".join(buf).strip())
    return out


def _line_of(section: str, key: str) -> int | None:
    """1-based line of ``key`` in table ``section`` (or of table ``key`` at the top level)
    of the current case file; lines inside multi-line arrays and strings are skipped."""
    current = "case"
    depth = 0                                   # bracket depth of an open multi-line value
    for i, t in enumerate(_code_lines(_TEXT), 1):
        if depth == 0:
            m = _HEADER.match(t)
            if m:
                current = m.group(1)
                if section == "case" and current == key:
                    return i
                continue
            k = _KEY.match(t)
            if k and k.group(1).strip("\"'") == key and current == section:
                return i
        depth = max(depth + t.count("[") + t.count("{") - t.count("]") - t.count("}"), 0)
    return None


def _where(section: str, key: str) -> str:
    line = _line_of(section, key)
    return f"{section}.{key}" + (f" (line {line})" if line else "")


def _check_keys(section: str, data: dict[str, Any], allowed: set[str]) -> None:
    if not isinstance(data, dict):
        raise InvalidInputError(section, "expected a table", value=type(data).__name__)
    for k in data:
        if k not in allowed:
            raise InvalidInputError(_where(section, k), f"unknown key; allowed: "
                                    f"{sorted(allowed)}", value=k)


def _typed(section: str, data: dict[str, Any], key: str, types: tuple[type, ...],
           default: Any = None) -> Any:
    """data[key] if it has one of ``types`` (bool is not a number here)."""
    if key not in data:
        return default
    v = data[key]
    if isinstance(v, bool) and bool not in types:
        ok = False
    else:
        ok = isinstance(v, types)
    if not ok:
        raise InvalidInputError(_where(section, key), f"expected "
                                f"{' or '.join(t.__name__ for t in types)}", value=v)
    return v


def _bound_from(key: str, val: Any) -> Bound:
    if isinstance(val, bool):
        raise InvalidInputError(_where("bounds", key), "expected a number, a list or a table",
                                value=val)
    if isinstance(val, dict):
        _check_keys(f"bounds.{key}", val, {"lower", "upper", "s"})
        if "lower" not in val or "upper" not in val:
            raise InvalidInputError(_where("bounds", key), "a table bound needs lower and upper")
        return Bound(lower=_floats("bounds", key, val["lower"]),
                     upper=_floats("bounds", key, val["upper"]),
                     s_table=None if "s" not in val else _floats("bounds", key, val["s"]))
    if isinstance(val, (int, float, list)):
        return Bound.symmetric(_floats("bounds", key, val))
    raise InvalidInputError(_where("bounds", key), "expected a number, a list or a table",
                            value=val)


def _floats(section: str, key: str, val: Any) -> np.ndarray:
    """A numeric array from a case-file value, or a typed error with the key's line."""
    if isinstance(val, bool) or (isinstance(val, list) and any(isinstance(x, bool)
                                                                for x in np.ravel(val))):
        raise InvalidInputError(_where(section, key), "expected numbers", value=val)
    try:
        return np.asarray(val, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(_where(section, key), "expected numbers (a number or a "
                                "rectangular array)", value=val) from None


def load_case_file(path: str | FsPath) -> dict[str, Any]:
    """Parse a TOML case file into robot, path, bounds, method, grid, extra, output."""
    p = FsPath(path)
    try:
        text = p.read_text()
        _TEXT[:] = text.splitlines()
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise InvalidInputError("case", "file not found", value=str(p)) from None
    except tomllib.TOMLDecodeError as exc:
        raise InvalidInputError("case", f"not valid TOML: {exc}", value=str(p)) from None
    _check_keys("case", data, _CASE_KEYS)
    rob = data.get("robot", {})
    _check_keys("robot", rob, _ROBOT_KEYS)
    for k, tp in (("builtin", (str,)), ("urdf", (str,)), ("stiffness", (list, int, float)),
                  ("motor_inertia", (list, int, float)), ("locked_joints", (list,)),
                  ("gravity", (list,)), ("name", (str,))):
        _typed("robot", rob, k, tp)
    case = None
    if "builtin" in rob:
        for k in rob:
            if k != "builtin":
                raise InvalidInputError(_where("robot", k), "not used with robot.builtin "
                                        "(give robot.urdf with stiffness and motor_inertia "
                                        "for a custom robot)", value=k)
        case = load_case(str(rob["builtin"]))
        robot: Robot = case.robot
    elif "urdf" in rob:
        for k in ("stiffness", "motor_inertia"):
            if k not in rob:
                raise InvalidInputError(f"robot.{k}", "required with robot.urdf")
        urdf = FsPath(rob["urdf"])
        if not urdf.is_absolute():
            urdf = p.parent / urdf
        robot = Robot.from_urdf(urdf, rob["stiffness"], rob["motor_inertia"],
                                locked_joints=rob.get("locked_joints", ()),
                                gravity=rob.get("gravity"), name=rob.get("name"))
    else:
        raise InvalidInputError("robot", "give robot.builtin or robot.urdf")
    pth = data.get("path", {"type": "builtin"})
    _check_keys("path", pth, _PATH_KEYS)
    kind = _typed("path", pth, "type", (str,), "builtin")
    applies = {"builtin": {"type"}, "straight": {"type", "start", "end"},
               "waypoints": {"type", "waypoints", "degree"},
               "cartesian": {"type", "frame", "points", "q_init", "axes", "degree"}}
    for k in pth:
        if kind in applies and k not in applies[kind]:
            raise InvalidInputError(_where("path", k), f"not used with path.type = {kind!r}",
                                    value=k)
    if kind == "builtin":
        if case is None:
            raise InvalidInputError("path.type", "a builtin path needs a builtin robot",
                                    value=kind)
        path = case.path
    elif kind == "straight":
        for k in ("start", "end"):
            if k not in pth:
                raise InvalidInputError(f"path.{k}", "required with path.type = 'straight'")
        path = StraightPath(_floats("path", "start", pth["start"]),
                            _floats("path", "end", pth["end"]))
    elif kind == "waypoints":
        path = SplinePath(_floats("path", "waypoints",
                                  _typed("path", pth, "waypoints", (list,))),
                          degree=_typed("path", pth, "degree", (int,), 7))
    elif kind == "cartesian":
        q_init = _typed("path", pth, "q_init", (list,))
        axes = _typed("path", pth, "axes", (list,), [0, 1, 2])
        if not all(isinstance(a, int) and not isinstance(a, bool) for a in axes):
            raise InvalidInputError(_where("path", "axes"), "expected integers 0, 1, 2",
                                    value=axes)
        path = CartesianPath(robot, _typed("path", pth, "frame", (str,)),
                             points=_floats("path", "points",
                                            _typed("path", pth, "points", (list,))),
                             q_init=None if q_init is None else _floats("path", "q_init", q_init),
                             axes=tuple(axes), degree=_typed("path", pth, "degree", (int,), 7))
    else:
        raise InvalidInputError(_where("path", "type"), "use builtin, straight, waypoints or "
                                "cartesian", value=kind)
    bnd = data.get("bounds", {})
    if not isinstance(bnd, dict):
        raise InvalidInputError("bounds", "expected a table")
    if case is not None and not bnd:
        bounds = case.bounds
    else:
        base = {} if case is None else {k: getattr(case.bounds, k)
                                        for k in Bounds.__dataclass_fields__
                                        if getattr(case.bounds, k) is not None}
        for k in bnd:
            if k not in Bounds.__dataclass_fields__:
                raise InvalidInputError(_where("bounds", k), "unknown quantity; known: "
                                        f"{sorted(Bounds.__dataclass_fields__)}", value=k)
        for k, v in bnd.items():
            b = _bound_from(k, v)
            try:                      # shapes, NaN, inf, order: checked here for the line
                b.validated(f"bounds.{k}", robot.joint_names)
            except InvalidInputError as exc:
                line = _line_of("bounds", k)
                if line is None:
                    raise
                raise InvalidInputError(f"{exc.field} (line {line})", exc.message,
                                        joint=exc.joint, value=exc.value) from None
            base[k] = b
        bounds = Bounds.from_mapping(base)
    pl = data.get("plan", {})
    _check_keys("plan", pl, _PLAN_KEYS)
    out = data.get("output", {})
    _check_keys("output", out, _OUTPUT_KEYS)
    ipopt = _typed("plan", pl, "ipopt", (dict,), {})
    for k, v in ipopt.items():
        if isinstance(v, (list, dict)):
            raise InvalidInputError(_where("plan", "ipopt"), f"option {k} must be a number "
                                    "or a string", value=v)
    options = PlanOptions(grid=_typed("plan", pl, "grid", (int,), 150),
                          refinements=_typed("plan", pl, "refinements", (int,), 3),
                          ipopt=ipopt,
                          solver=_typed("plan", pl, "solver", (str,), "local"),
                          bound=_typed("plan", pl, "bound", (bool,), False),
                          time_limit=float(_typed("plan", pl, "time_limit", (int, float),
                                                  60.0)),
                          gap=float(_typed("plan", pl, "gap", (int, float), 1e-3)))
    for k, tp in (("rate", (int, float)), ("csv", (str,)), ("npz", (str,)), ("json", (str,)),
                  ("yaml", (str,)), ("plot", (str,))):
        _typed("output", out, k, tp)
    return {"robot": robot, "path": path, "bounds": bounds,
            "method": Method.parse(_typed("plan", pl, "method", (str,), "ed")),
            "grid": options.grid, "options": options,
            "extra": list(_typed("plan", pl, "extra", (list,), [])), "output": out}
