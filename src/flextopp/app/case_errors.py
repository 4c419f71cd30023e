"""The case file's errors: pydantic's validation errors and the builders' typed errors as
one :class:`~flextopp.errors.InvalidInputError` that names the dotted key, the joint, the
value and the line (:mod:`flextopp.app.tomllines` finds the lines)."""

from __future__ import annotations

import difflib
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Mapping, Sequence

from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

from ..cases import BUILTIN_NAMES
from ..core.constraints import Method
from ..errors import InvalidInputError
from .tomllines import KeyPath, line_of
from .schema import (PATH_MODELS, PATH_TYPES, PER_JOINT_KEYS, TABLES, BoundTableSpec,
                     BuiltinRobotSpec, CaseSpec, UrdfRobotSpec, keys_of, robot_tag)

__all__ = ["from_validation", "relocated", "located", "field_at"]


class _Abbreviated:
    """A long value shown by the start of its repr in an error message."""

    def __init__(self, value: object, width: int = 80) -> None:
        self.value = value
        self.text = repr(value)[:width - 4] + " ..."

    def __repr__(self) -> str:
        return self.text


def _shown(value: object, width: int = 80) -> object:
    return value if len(repr(value)) <= width else _Abbreviated(value, width)


def field_at(key: str, line: int | None) -> str:
    return key + (f" (line {line})" if line is not None else "")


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
    if len(table) != 1 or table[0] not in TABLES:
        return []
    models = list(TABLES[table[0]])
    used: type[BaseModel] | None = None
    value = data.get(table[0])
    if table[0] == "robot":
        used = BuiltinRobotSpec if robot_tag(value) == "<builtin>" else UrdfRobotSpec
    elif table[0] == "path" and isinstance(value, dict):
        kind = value.get("type", "builtin")
        used = PATH_MODELS.get(kind) if isinstance(kind, str) else None
    if used is not None:
        models.remove(used)
        models.insert(0, used)
    return models


def _unknown_key(keys: tuple[str, ...], data: Mapping[str, Any]) -> str:
    key, table = keys[-1], keys[:-1]
    models = _table_models(table, data)
    allowed = keys_of(models[0]) if models else []
    if key in allowed:                     # an alias given twice, e.g. s and s_table
        return "given twice (s and s_table are the same key)"
    if any(key in keys_of(m) for m in models[1:]):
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
    elif table and key in TABLES:
        hint = (f"did you mean the table [{key}] (keys after a [{table[0]}] header belong "
                f"to {table[0]})? ")
    else:
        elsewhere = [t for t, ms in TABLES.items()
                     if (t,) != table and any(key in keys_of(m) for m in ms)]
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
                or keys[:2] in PER_JOINT_KEYS):
            joint = f"index {ints.pop()}"
            if ints:
                message = f"at row {', '.join(str(i) for i in ints)}: {message}"
        elif ints:
            message = f"at {''.join(f'[{i}]' for i in ints)}: {message}"
    line = line_of(lines, full)
    shown = None if typ == "missing" else _shown(value)
    return line, InvalidInputError(field_at(".".join(keys) or "case", line), message,
                                   joint=joint, value=shown)


def from_validation(exc: ValidationError, data: Mapping[str, Any],
                     lines: Mapping[KeyPath, int]) -> InvalidInputError:
    """The first problem in the file (by line) as a typed error."""
    found = [_error_from(e, data, lines) for e in exc.errors(include_url=False)]
    found.sort(key=lambda le: float("inf") if le[0] is None else le[0])
    return found[0][1]


def relocated(exc: InvalidInputError, key: str, lines: Mapping[KeyPath, int]
               ) -> InvalidInputError:
    """``exc`` re-raised under case-file key ``key`` with its line (same error class)."""
    line = line_of(lines, tuple(int(k) if k.isdigit() else k for k in key.split(".")))
    try:
        return type(exc)(field_at(key, line), exc.message, joint=exc.joint, value=exc.value)
    except TypeError:                                  # pragma: no cover - other signature
        return InvalidInputError(field_at(key, line), exc.message, joint=exc.joint,
                                 value=exc.value)


@contextmanager
def located(lines: Mapping[KeyPath, int], key_of: Callable[[str], str]) -> Iterator[None]:
    """Errors raised while building an object get the case-file key and line; ``key_of``
    maps the library's field name (e.g. ``"q_start"``) to the key (``"path.start"``)."""
    try:
        yield
    except InvalidInputError as exc:
        raise relocated(exc, key_of(exc.field), lines) from None
    except ValueError as exc:                 # a numerical library's complaint
        raise relocated(InvalidInputError("", str(exc)), key_of(""), lines) from None


