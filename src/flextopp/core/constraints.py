"""Stage 4b: bounds, constraints and methods, in the canonical form solvers consume.

A :class:`QuantityConstraint` is a :class:`~flextopp.core.quantities.Quantity` with a :class:`Bound`; on a
grid it yields a :class:`CanonicalConstraint` (the quantity's :class:`LinearForm` plus lower
and upper bound arrays).  Constraints know nothing about solvers.  A :class:`Method` (R, IC,
ED) is just a set of quantities.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, fields
from enum import Enum
from typing import Iterable, Mapping, Sequence

import numpy as np

from .dynamics import ProjectedDynamics
from ..errors import InvalidInputError
from .elastic import SPRING_QUANTITIES, SpringForm, signal_form
from .quantities import LinearForm, Quantity
from ..model.robot import Robot

__all__ = ["Bound", "Bounds", "Method", "METHOD_QUANTITIES", "METHOD_OPTIONAL",
           "method_quantities", "QuantityConstraint",
           "CanonicalConstraint", "constraints_for", "motor_columns", "column_names"]


@dataclass(frozen=True)
class Bound:
    """lower <= x <= upper per joint, constant or tabulated in s (linear interpolation).

    ``lower``/``upper`` have shape (n,) for a constant bound, or (len(s_table), n) together
    with a strictly increasing ``s_table`` covering [0, 1].
    """

    lower: np.ndarray
    upper: np.ndarray
    s_table: np.ndarray | None = None

    @classmethod
    def symmetric(cls, value: float | Sequence[float] | np.ndarray) -> "Bound":
        v = np.asarray(value, dtype=float)
        return cls(lower=-v, upper=v)

    def validated(self, field_name: str, joint_names: Sequence[str]) -> "Bound":
        n = len(joint_names)
        try:
            lo = np.asarray(self.lower, dtype=float)
            hi = np.asarray(self.upper, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError(field_name, "bounds must be numbers",
                                    value=(self.lower, self.upper)) from None
        rows = 1
        st = None
        if self.s_table is not None:
            st = np.asarray(self.s_table, dtype=float)
            if st.ndim != 1 or st.size < 2 or not np.all(np.isfinite(st)) or \
                    not np.all(np.diff(st) > 0) or abs(st[0]) > 1e-12 or abs(st[-1] - 1) > 1e-12:
                raise InvalidInputError(f"{field_name}.s_table", "must increase strictly "
                                        "from 0 to 1", value=np.asarray(self.s_table).tolist())
            rows = st.size
        out = []
        for tag, arr in (("lower", lo), ("upper", hi)):
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            if st is None:
                if arr.shape != (n,):
                    raise InvalidInputError(f"{field_name}.{tag}", f"expected {n} values "
                                            f"(one per joint)", value=arr.tolist())
                arr = arr[None, :]
            else:
                if arr.shape == (n,):
                    arr = np.repeat(arr[None, :], rows, axis=0)
                if arr.shape != (rows, n):
                    raise InvalidInputError(f"{field_name}.{tag}", f"expected shape "
                                            f"{(rows, n)} for a tabulated bound",
                                            value=arr.shape)
            if not np.all(np.isfinite(arr)):      # (the search only where one is bad)
                for (r, j) in np.argwhere(np.isnan(arr)):
                    raise InvalidInputError(f"{field_name}.{tag}", "bound is NaN",
                                            joint=joint_names[j], value=float(arr[r, j]))
                for (r, j) in np.argwhere(np.isinf(arr)):
                    raise InvalidInputError(f"{field_name}.{tag}", "bound is infinite; leave "
                                            "the quantity unbounded or give a finite value",
                                            joint=joint_names[j], value=float(arr[r, j]))
            out.append(arr)
        lo2, hi2 = out
        if not np.all(lo2 < hi2):
            for (r, j) in np.argwhere(~(lo2 < hi2)):
                raise InvalidInputError(field_name, "lower bound must be below upper bound",
                                        joint=joint_names[j],
                                        value=(float(lo2[r, j]), float(hi2[r, j])))
        return Bound(lower=lo2 if st is not None else lo2[0],
                     upper=hi2 if st is not None else hi2[0], s_table=st)

    def restricted(self, s0: float, s1: float = 1.0) -> "Bound":
        """The same bound on the part [s0, s1] of the path, in its coordinate
        sigma = (s - s0) / (s1 - s0) (a validated bound; a constant one is unchanged): the
        table's points inside, its values at s0 and s1, so the interpolant is the same."""
        if self.s_table is None:
            return self
        st = np.asarray(self.s_table, dtype=float)
        inside = st[(st > s0) & (st < s1)]
        pts = np.concatenate([[s0], inside, [s1]])
        lo, hi = self.at(pts)
        return Bound(lower=lo, upper=hi, s_table=(pts - s0) / (s1 - s0))

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) at the points s, each of shape (len(s), n)."""
        lo = np.asarray(self.lower, dtype=float)
        hi = np.asarray(self.upper, dtype=float)
        if self.s_table is None:
            return (np.broadcast_to(lo, (s.size, lo.size)).copy(),
                    np.broadcast_to(hi, (s.size, hi.size)).copy())
        st = np.asarray(self.s_table)
        interp = np.stack
        return (interp([np.interp(s, st, lo[:, i]) for i in range(lo.shape[1])], axis=1),
                interp([np.interp(s, st, hi[:, i]) for i in range(hi.shape[1])], axis=1))


@dataclass(frozen=True)
class Bounds:
    """Bounds per quantity (SI units); ``None`` means unbounded.

    ``rigid_torque`` is the bound of method R on (M + B) q'' + C q' + G; when it is not given,
    R uses ``motor_torque``.  As in a case file, a number or a per-joint list x stands for
    the symmetric bound [-x, x]; an unknown quantity is an error at construction.
    """

    def __new__(cls, *args: object, **kwargs: object) -> "Bounds":
        names = [f for f in cls.__dataclass_fields__]
        for key in kwargs:
            if key not in names:
                near = difflib.get_close_matches(key, names, n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                raise InvalidInputError(f"bounds.{key}", f"unknown quantity; {hint}known: "
                                        f"{names}", value=key)
        return super().__new__(cls)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None or isinstance(v, Bound):
                continue
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                arr = None
            if arr is None or arr.ndim > 1:
                raise InvalidInputError(f"bounds.{f.name}", "expected a Bound, a number or a "
                                        "list of numbers, one per joint (x: the symmetric "
                                        "bound [-x, x])", value=repr(v))
            if np.any(arr <= 0):
                raise InvalidInputError(f"bounds.{f.name}", "a symmetric bound [-x, x] needs "
                                        "x > 0 (give ft.Bound(lower, upper) for another "
                                        "range)", value=arr.tolist())
            object.__setattr__(self, f.name, Bound.symmetric(arr))

    link_velocity: Bound | None = None
    link_acceleration: Bound | None = None
    link_jerk: Bound | None = None
    link_snap: Bound | None = None
    motor_angle: Bound | None = None
    motor_velocity: Bound | None = None
    motor_torque: Bound | None = None
    elastic_deflection: Bound | None = None
    elastic_torque: Bound | None = None
    rigid_torque: Bound | None = None

    def get(self, quantity: Quantity | str) -> Bound | None:
        quantity = Quantity(quantity)
        if quantity is Quantity.RIGID_TORQUE and self.rigid_torque is None:
            return self.motor_torque
        return getattr(self, quantity.value, None)

    def validated(self, robot: Robot) -> "Bounds":
        kw = {}
        for f in fields(self):
            b = getattr(self, f.name)
            if b is not None and not isinstance(b, Bound):
                raise InvalidInputError(f"bounds.{f.name}", "expected a flextopp Bound",
                                        value=type(b).__name__)
            kw[f.name] = None if b is None else b.validated(f"bounds.{f.name}",
                                                             robot.joint_names)
        return Bounds(**kw)

    def restricted(self, s0: float, s1: float = 1.0) -> "Bounds":
        """Every bound on the part [s0, s1] of the path (:meth:`Bound.restricted`)."""
        return Bounds(**{f.name: None if getattr(self, f.name) is None
                         else getattr(self, f.name).restricted(s0, s1) for f in fields(self)})

    @classmethod
    def from_mapping(cls, data: Mapping[str, Bound | float | Sequence[float]]) -> "Bounds":
        names = {f.name for f in fields(cls)}
        kw = {}
        for key, val in data.items():
            if key not in names:
                raise InvalidInputError(f"bounds.{key}", f"unknown quantity; known: "
                                        f"{sorted(names)}", value=key)
            kw[key] = val if isinstance(val, Bound) else Bound.symmetric(val)
        return cls(**kw)


class Method(str, Enum):
    """The paper's three planning methods, and ``bounds``: exactly the bounds given."""

    R = "r"     #: rigid model, torque of (M + B) q'' + C q' + G (kinematic without a torque bound)
    IC = "ic"   #: integrator chain: link velocity, acceleration, jerk, snap
    ED = "ed"   #: elastic dynamics: link vel/acc, motor angle/velocity/torque, deflection
    BOUNDS = "bounds"   #: every quantity that has a bound, any combination

    @classmethod
    def parse(cls, value: "Method | str") -> "Method":
        if isinstance(value, Method):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise InvalidInputError("method", "unknown method; use r, ic, ed or bounds",
                                    value=value) from None


METHOD_QUANTITIES: dict[Method, tuple[Quantity, ...]] = {
    Method.R: (Quantity.LINK_VELOCITY, Quantity.LINK_ACCELERATION),
    Method.IC: (Quantity.LINK_VELOCITY, Quantity.LINK_ACCELERATION, Quantity.LINK_JERK,
                Quantity.LINK_SNAP),
    Method.ED: (Quantity.LINK_VELOCITY, Quantity.LINK_ACCELERATION, Quantity.MOTOR_ANGLE,
                Quantity.MOTOR_VELOCITY, Quantity.MOTOR_TORQUE, Quantity.ELASTIC_DEFLECTION),
    Method.BOUNDS: (),
}


#: quantities a method also constrains when the user bounds them: ED bounds the elastic
#: torque "or" the deflection (docs/formulation.md §4)
METHOD_OPTIONAL: dict[Method, tuple[Quantity, ...]] = {
    Method.ED: (Quantity.ELASTIC_TORQUE,),
    Method.R: (Quantity.RIGID_TORQUE,),     # R without a torque bound is kinematic
}


def method_quantities(method: Method, bounds: Bounds) -> tuple[Quantity, ...]:
    """The quantities ``method`` constrains with these bounds: its own, the optional ones
    that have a bound, and for ``bounds`` every quantity whose own bound is set."""
    if method is Method.BOUNDS:
        given = tuple(q for q in Quantity if getattr(bounds, q.value, None) is not None)
        if not given:
            raise InvalidInputError("bounds", "method 'bounds' needs at least one bound")
        return given
    optional = tuple(q for q in METHOD_OPTIONAL.get(method, ()) if bounds.get(q) is not None)
    return tuple(dict.fromkeys(METHOD_QUANTITIES[method] + optional))


@dataclass(frozen=True)
class CanonicalConstraint:
    """lower <= form(b, a) <= upper on a grid; arrays of shape (len(s), n).

    ``form`` is a :class:`LinearForm`, or for a motor-side quantity of a robot with
    nonlinear springs a :class:`~flextopp.core.elastic.SpringForm` (``linear`` tells).

    ``boundary`` marks the equality rows of a boundary state in motion
    (:mod:`flextopp.transcription.boundary`): their columns are the fixed time derivatives
    of s (not joints), they are finite only at the end points, and ``form.quantity`` is only
    nominal there.  Every solver consumes them as any other row."""

    form: LinearForm | SpringForm
    lower: np.ndarray
    upper: np.ndarray
    boundary: str | None = None
    #: a user or Cartesian constraint's name and its columns' names
    #: (:mod:`flextopp.core.path_constraints`; ``form.quantity`` is then only nominal)
    name: str | None = None
    columns: tuple[str, ...] | None = None

    @property
    def quantity(self) -> Quantity:
        return self.form.quantity

    @property
    def key(self) -> str:
        """The bound's name: its quantity's, or the constraint's."""
        return self.form.quantity.value if self.name is None else self.name

    def column_names(self, robot: Robot) -> list[str]:
        """The names of the row's columns: joints, motors, or the constraint's components."""
        if self.columns is not None:
            return list(self.columns)
        return column_names(robot, self.form.quantity)

    @property
    def linear(self) -> bool:
        """Whether the row is a :class:`LinearForm` (affine in the monomials)."""
        return isinstance(self.form, LinearForm)

    def _half(self) -> np.ndarray:
        width = self.upper - self.lower
        # equal bounds (an equality row) keep their own scale
        return np.where(np.isfinite(width) & (width > 0), 0.5 * width, 1.0)

    def scaled_spring(self) -> tuple[SpringForm, np.ndarray, np.ndarray]:
        """:meth:`scaled` of a spring row: the form divided by the half-width."""
        assert isinstance(self.form, SpringForm)
        half = self._half()
        return self.form.divided(half), self.lower / half, self.upper / half

    def scaled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(coefficients, lower, upper) divided by the bound's half-width where both bounds
        are finite, so that every row reads -1 <= . <= 1 up to a shift: the rows of all
        quantities and joints equally scaled for the solvers."""
        assert isinstance(self.form, LinearForm)
        half = self._half()
        return self.form.coeffs / half[:, :, None], self.lower / half, self.upper / half


@dataclass(frozen=True)
class QuantityConstraint:
    """A bound on one quantity; turns itself into canonical form on a grid."""

    quantity: Quantity
    bound: Bound = field(repr=False)

    def with_bound(self, bound: Bound) -> "QuantityConstraint":
        return QuantityConstraint(self.quantity, bound)

    def canonical(self, pd: ProjectedDynamics, robot: Robot,
                  s_of_grid: np.ndarray) -> CanonicalConstraint:
        """``s_of_grid`` is the original path coordinate of each grid point (where bounds
        tabulated in s are read; ``pd.s`` is the re-timed coordinate u)."""
        lo, hi = motor_columns(robot, self.quantity,
                               *self.bound.at(np.asarray(s_of_grid, dtype=float)))
        return CanonicalConstraint(signal_form(self.quantity, pd, robot), lo, hi)


def motor_columns(robot: Robot, quantity: Quantity, *arrays: np.ndarray
                  ) -> tuple[np.ndarray, ...]:
    """Arrays per joint (points x joints), e.g. a bound, as the columns of ``quantity``:
    a joint's bound holds for each of its motors (a pair's two) in the motor-side
    quantities (:attr:`Robot.motor_joints`); unchanged otherwise."""
    if not robot.has_pairs or Quantity(quantity) not in SPRING_QUANTITIES:
        return arrays
    cols = robot.motor_joints
    return tuple(a[:, cols] for a in arrays)


def column_names(robot: Robot, quantity: Quantity | str) -> list[str]:
    """The names of ``quantity``'s columns: the joints', or the motors'."""
    if robot.has_pairs and Quantity(quantity) in SPRING_QUANTITIES:
        return robot.motor_names
    return robot.joint_names


def constraints_for(quantities: Iterable[Quantity | str], bounds: Bounds,
                    method: "Method | None" = None) -> list[QuantityConstraint]:
    """The constraints for ``quantities``; a quantity with no bound is an input error."""
    out = []
    seen = set()
    for q in quantities:
        q = Quantity(q)
        if q in seen:
            continue
        seen.add(q)
        b = bounds.get(q)
        if b is None:
            name = "motor_torque (or rigid_torque)" if q is Quantity.RIGID_TORQUE else q.value
            who = "the method" if method is None else f"method {method.value.upper()}"
            raise InvalidInputError(f"bounds.{name}", f"{who} needs this bound (method "
                                    "'bounds' plans with exactly the bounds given)")
        out.append(QuantityConstraint(q, b))
    return out
