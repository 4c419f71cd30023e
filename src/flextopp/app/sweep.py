"""Sweeps: one base case and a ``[sweep]`` table of dotted case keys, each with a list of
values, expanded into many case-file tables (docs/batch.md).

::

    [robot]
    builtin = "qb-2dof"

    [sweep]
    "robot.stiffness_scale" = [0.25, 0.5, 1, 2, 4]
    "plan.method" = ["r", "ic", "ed"]
    mode = "product"            # every combination (the default); "zip": the i-th values

A key is any key of a case file (``robot.stiffness_scale``, ``plan.grid``, ``bounds.motor_torque``,
``path.end`` ...), quoted or written as a sub-table (``[sweep.plan]`` with ``method = [...]``).
With ``mode = "product"`` the first key varies slowest.  Every expanded case is validated by
the case-file schema (:func:`flextopp.app.casefile.parse_data`) before anything runs; an
invalid one is an :class:`~flextopp.errors.InvalidInputError` naming the sweep key, its line
and the value.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import InvalidInputError
from ..path.states import PathState
from .casefile import parse_data, read_case_data
from .schema import CaseSpec
from .tomllines import KeyPath, key_lines

__all__ = ["Sweep", "ExpandedCase", "expand_sweep", "load_sweep", "spec_states", "SWEEP_MODES",
           "MAX_CASES"]

SWEEP_MODES = ("product", "zip")
#: a sweep expanding to more cases than this is refused (a typo in a product, most likely)
MAX_CASES = 1_000_000

_LINE = re.compile(r"\s*\(line \d+\)")


def _plain(value: object, where: str) -> Any:
    """``value`` as TOML/JSON data (numpy arrays and scalars, tuples accepted)."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where)
    if isinstance(value, np.generic):
        return _plain(value.item(), where)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v, where) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v, where) for k, v in value.items()}
    raise InvalidInputError(where, f"a value of type {type(value).__name__} cannot be "
                            "written in a case file", value=repr(value)[:80])


@dataclass(frozen=True)
class ExpandedCase:
    """One case of a sweep: its case-file table, the swept values and the validated spec."""

    index: int                        #: position in the sweep (0-based)
    data: dict[str, Any]              #: the case-file table (no [sweep])
    swept: dict[str, Any]             #: sweep key -> value of this case
    spec: CaseSpec = field(repr=False)


@dataclass(frozen=True, eq=False)
class Sweep:
    """A base case (a case file's table, without ``[sweep]``) and the swept keys.

    ``axes`` maps each dotted case key to its list of values (in order); ``mode`` is
    ``"product"`` (every combination, the first key slowest) or ``"zip"`` (the i-th value of
    every key; equal lengths).  ``base_dir`` is the folder a relative URDF is read from;
    ``source`` and ``text`` (the sweep file and its text) locate errors."""

    base: Mapping[str, Any]
    axes: Mapping[str, Sequence[Any]]
    mode: str = "product"
    base_dir: str | os.PathLike[str] = "."
    source: str | None = None
    text: str = field(default="", repr=False)
    #: sweep key -> its key path as written in the file (for the line of an error)
    written: Mapping[str, KeyPath] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.base, Mapping):
            raise InvalidInputError("sweep", "the base case must be a case-file table",
                                    value=type(self.base).__name__)
        base = _plain(self.base, "case")
        base.pop("sweep", None)
        object.__setattr__(self, "base", base)
        if self.mode not in SWEEP_MODES:
            raise InvalidInputError(self._where("mode", ("sweep", "mode")),
                                    "use 'product' (every combination, the default) or 'zip'",
                                    value=self.mode)
        if not isinstance(self.axes, Mapping) or not self.axes:
            raise InvalidInputError(self._where(None), "needs at least one dotted case key "
                                    "with a list of values, e.g. \"plan.method\" = "
                                    "[\"ic\", \"ed\"]")
        axes: dict[str, tuple[Any, ...]] = {}
        for key, values in self.axes.items():
            where = self._where(key)
            parts = str(key).split(".")
            if len(parts) < 2 or not all(parts):
                raise InvalidInputError(where, "a sweep key is a dotted case key "
                                        "(table.key, e.g. robot.stiffness_scale)", value=key)
            if parts[0] == "sweep":
                raise InvalidInputError(where, "a sweep cannot sweep itself", value=key)
            if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence,
                                                                           np.ndarray)):
                raise InvalidInputError(where, "expected a list of values (one per case)",
                                        value=values)
            vals = tuple(_plain(v, where) for v in values)
            if not vals:
                raise InvalidInputError(where, "needs at least one value", value=[])
            for other in axes:
                if other.startswith(key + ".") or key.startswith(other + "."):
                    raise InvalidInputError(where, f"overlaps the sweep key {other}",
                                            value=key)
            axes[str(key)] = vals
        if self.mode == "zip":
            (k0, v0), *rest = axes.items()
            for k, v in rest:
                if len(v) != len(v0):
                    raise InvalidInputError(self._where(k), f"mode = 'zip' needs lists of "
                                            f"equal length: {k0} has {len(v0)} values, {k} "
                                            f"has {len(v)}", value=list(v))
        object.__setattr__(self, "axes", axes)
        n = len(self)
        if n > MAX_CASES:
            raise InvalidInputError(self._where(None), f"expands to {n} cases, more than "
                                    f"{MAX_CASES}", value=n)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_data(cls, data: Mapping[str, Any], *, base_dir: str | os.PathLike[str] = ".",
                  source: str | None = None, text: str = "") -> "Sweep":
        """A sweep from a case file's table with a ``[sweep]`` table (the rest is the base
        case; it may be empty when the sweep is applied to other case files)."""
        table = data.get("sweep")
        if not isinstance(table, Mapping):
            raise InvalidInputError(_at("sweep", key_lines(text), ("sweep",)),
                                    "expected a [sweep] table of dotted case keys",
                                    value=None if table is None else type(table).__name__)
        axes: dict[str, Any] = {}
        written: dict[str, KeyPath] = {}
        mode = table.get("mode", "product")
        for key, values, path in _flatten(table):
            axes[key] = values
            written[key] = path
        base = {k: v for k, v in data.items() if k != "sweep"}
        return cls(base=base, axes=axes, mode=mode, base_dir=base_dir, source=source,
                   text=text, written=written)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> "Sweep":
        """The sweep of a TOML file with a ``[sweep]`` table (and its base case, if any)."""
        p = FsPath(path)
        data, text = read_case_data(p)
        return cls.from_data(data, base_dir=p.parent, source=str(path), text=text)

    def with_base(self, data: Mapping[str, Any], *, base_dir: str | os.PathLike[str] = ".",
                  source: str | None = None, text: str = "") -> "Sweep":
        """The same swept keys over another base case.  Errors keep this sweep's lines."""
        return replace(self, base=data, base_dir=base_dir, source=source,
                       text=self.text or text)

    @property
    def has_base(self) -> bool:
        """True if the base case has tables of its own (at least [robot])."""
        return bool(self.base)

    # ------------------------------------------------------------------ expansion
    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.axes)

    def __len__(self) -> int:
        sizes = [len(v) for v in self.axes.values()]
        return sizes[0] if self.mode == "zip" else math.prod(sizes)

    def points(self) -> list[dict[str, Any]]:
        """The swept values of every case, in order."""
        keys, values = list(self.axes), list(self.axes.values())
        combos = itertools.product(*values) if self.mode == "product" else zip(*values)
        return [dict(zip(keys, c)) for c in combos]

    def expand(self) -> list[ExpandedCase]:
        """Every case, validated by the case-file schema (an invalid one raises, naming the
        sweep key and its value)."""
        points = self.points()
        out: list[ExpandedCase] = []
        for i, point in enumerate(points):
            data = self._apply(point)
            try:
                spec = parse_data(data, source=self.source)
                spec_states(spec)
            except InvalidInputError as exc:
                raise self._blame(exc, point, i, len(points)) from None
            out.append(ExpandedCase(i, data, point, spec))
        return out

    def _apply(self, point: Mapping[str, Any]) -> dict[str, Any]:
        data: dict[str, Any] = copy.deepcopy(dict(self.base))
        for key, value in point.items():
            parts = key.split(".")
            node = data
            for j, part in enumerate(parts[:-1]):
                nxt = node.setdefault(part, {})
                if not isinstance(nxt, dict):
                    raise InvalidInputError(self._where(key), f"{'.'.join(parts[:j + 1])} "
                                            "is not a table in the base case", value=nxt)
                node = nxt
            node[parts[-1]] = copy.deepcopy(value)
        return data

    # ------------------------------------------------------------------ errors
    def _where(self, key: str | None, path: KeyPath | None = None) -> str:
        if key is None:
            return _at("sweep", key_lines(self.text), ("sweep",))
        if path is None:
            path = self.written.get(key, ("sweep", key))
        return _at(f'sweep."{key}"' if "." in key else f"sweep.{key}", key_lines(self.text),
                   path)

    def _blame(self, exc: InvalidInputError, point: Mapping[str, Any], i: int,
               n: int) -> InvalidInputError:
        """The schema's error on expanded case ``i`` as an error of the sweep key that
        caused it (or of the combination, if no single key did)."""
        bad = _LINE.sub("", exc.field)
        joint = "" if exc.joint is None else f" (joint {exc.joint})"
        got = "" if exc.value is None else f" [got {exc.value!r}]"
        what = f"{bad}{joint}: {exc.message}{got}"
        table = bad.split(".")[0]
        for related in (lambda k: bad == k or bad.startswith(k + ".")
                        or k.startswith(bad + "."),          # the key, or its table's key
                        lambda k: k.split(".")[0] == table):  # a key of the same table
            for key, value in point.items():
                if related(key):
                    return InvalidInputError(self._where(key), f"case {i + 1} of {n} is "
                                             f"invalid: {what}", value=value)
        combo = ", ".join(f"{k} = {v!r}" for k, v in point.items())
        return InvalidInputError(self._where(None), f"case {i + 1} of {n} ({combo}) is "
                                 f"invalid: {exc}")


def _at(key: str, lines: Mapping[KeyPath, int], path: KeyPath) -> str:
    for j in range(len(path), 0, -1):
        line = lines.get(path[:j])
        if line is not None:
            return f"{key} (line {line})"
    return key


def _flatten(table: Mapping[str, Any], prefix: tuple[str, ...] = (),
             written: KeyPath = ("sweep",)) -> list[tuple[str, Any, KeyPath]]:
    """(dotted key, values, key path as written) of a [sweep] table; sub-tables are key
    prefixes (``[sweep.plan]`` with ``method = [...]`` is ``plan.method``)."""
    out: list[tuple[str, Any, KeyPath]] = []
    for k, v in table.items():
        if not prefix and k == "mode":
            continue
        parts = prefix + tuple(str(k).split("."))
        path = written + (k,)
        if isinstance(v, Mapping):
            out.extend(_flatten(v, parts, path))
        else:
            out.append((".".join(parts), v, path))
    return out


def spec_states(spec: CaseSpec, text: str = "") -> tuple[PathState | None, PathState | None]:
    """The boundary states of a validated spec ([start], [end]; None when absent), checked
    as :func:`flextopp.plan` checks them (:meth:`PathState.validated`: e.g. s_dot = 0 with
    s_ddot != 0 is not rest), so that a batch refuses such a case before anything runs;
    ``text``, the case file's, gives the line of an error."""
    out: list[PathState | None] = []
    for which in ("start", "end"):
        st = getattr(spec, which)
        if st is None:
            out.append(None)
            continue
        try:
            out.append(PathState(float(st.s_dot), float(st.s_ddot),
                                 float(st.s_dddot)).validated(which))
        except InvalidInputError as exc:
            where = _at(exc.field, key_lines(text), tuple(exc.field.split(".")))
            raise InvalidInputError(where, exc.message, joint=exc.joint,
                                    value=exc.value) from None
    return out[0], out[1]


def load_sweep(path: str | os.PathLike[str]) -> Sweep:
    """:meth:`Sweep.from_file`."""
    return Sweep.from_file(path)


def expand_sweep(sweep: Sweep | Mapping[str, Any] | str | os.PathLike[str]
                 ) -> list[dict[str, Any]]:
    """The case-file tables of a sweep (a :class:`Sweep`, a case-file table with a
    ``[sweep]`` table, or such a file), each validated by the schema."""
    if isinstance(sweep, Mapping):
        sweep = Sweep.from_data(sweep, base_dir=os.getcwd())
    elif not isinstance(sweep, Sweep):
        sweep = Sweep.from_file(sweep)
    return [c.data for c in sweep.expand()]
