"""Stage 4c: bounds beyond the built-in quantities, in the same canonical form.

A :class:`Constraint` bounds a vector x of m components that the user, or one of the
Cartesian constructors, defines along the path:

* second order (toppra's ``SecondOrderConstraint`` form): x = A(q) q'' + q'^T B(q) q' + f(q)
  (q' and q'' here the time derivatives), with q_dot = q_u u_dot and
  q_ddot = q_uu u_dot^2 + q_u u_ddot in the re-timed coordinate u, b = u_dot^2 and
  u_ddot = a1 / 2::

      x = f(q) + (A q_uu + q_u^T B q_u) b + (A q_u / 2) a1

  a row affine in the monomials 1, b, a1 (:class:`~flextopp.core.quantities.LinearForm`);
* first order: x = A(q) q_dot = sqrt(b) A(q) q_u, a velocity-level row, or with ``norm``
  its Euclidean norm ||A q_u|| sqrt(b) (one row: speed squared is linear in b).

The Cartesian bounds are such constraints on a frame of the robot's model (Pinocchio):
``cartesian_speed`` and ``cartesian_angular_speed`` (norms of the frame's linear velocity of
its origin and angular velocity, world-aligned axes), ``cartesian_acceleration`` (per world
axis: the classical acceleration of the frame's origin, its b-coefficient the classical
acceleration at v = q_u, a = q_uu, its a1-coefficient half the velocity J q_u).

Each yields a :class:`~flextopp.core.constraints.CanonicalConstraint` named after the
constraint, its columns after its components, which every solver consumes as any other row;
the dense verification evaluates the same definition at its own points
(docs/formulation.md §8).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from ..errors import InvalidInputError
from ..model.robot import Robot
from .constraints import Bound, CanonicalConstraint
from .dynamics import ProjectedDynamics
from .monomials import INDEX
from .quantities import COLUMN_PREFIXES, LinearForm, Quantity

__all__ = ["Constraint", "RESERVED_NAMES"]

#: names a constraint may not take: the built-in quantities' and the sampled columns'
RESERVED_NAMES = frozenset({q.value for q in Quantity} | {"t", "s", "s_dot", "s_ddot", "q"}
                           | set(COLUMN_PREFIXES) | set(COLUMN_PREFIXES.values()))

#: what a constraint evaluates at points: (robot, the path's jet there) -> coefficient arrays
#: (points, m): order 1 (V,) with x = sqrt(b) V; order 2 (c0, cb, ca) with
#: x = c0 + cb b + ca a1
Rows = Callable[[Robot, ProjectedDynamics], tuple[np.ndarray, ...]]

_WORLD = "LOCAL_WORLD_ALIGNED"


@dataclass(frozen=True, eq=False)
class Constraint:
    """A bound lower <= x <= upper on a vector x of the motion that no built-in quantity is:
    build one with :meth:`second_order`, :meth:`first_order` or a Cartesian constructor
    (:meth:`cartesian_speed`, :meth:`cartesian_angular_speed`,
    :meth:`cartesian_acceleration`) and pass it to ``flextopp.plan(..., constraints=[...])``.
    It is planned, verified densely and named in an infeasibility like the built-in bounds
    (``name``, its components ``labels``)."""

    name: str
    order: int                          #: 1: velocity level, 2: acceleration level
    rows: Rows = field(repr=False)
    bound: Bound = field(repr=False)    #: per component; constant or tabulated in s
    labels: tuple[str, ...]
    norm: bool = False                  #: order 1: the Euclidean norm of the components
    frame: str | None = None            #: the Cartesian constraints' frame
    kind: str = "user"
    unit: str = ""                      #: of x (SI; the user's own for a user constraint)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def second_order(cls, name: str, A: Callable[[np.ndarray], np.ndarray],
                     B: Callable[[np.ndarray], np.ndarray] | None = None,
                     f: Callable[[np.ndarray], np.ndarray] | None = None, *,
                     lower: float | Sequence[float] | None = None,
                     upper: float | Sequence[float] | None = None,
                     bound: Bound | float | Sequence[float] | None = None,
                     labels: Sequence[str] | None = None, unit: str = "") -> "Constraint":
        """x = A(q) q_ddot + q_dot^T B(q) q_dot + f(q) within [lower, upper] (or the
        symmetric ``bound``, or a :class:`Bound` tabulated in s), toppra's second-order form:
        ``A(q)`` is (m, n), ``B(q)`` (m, n, n) (component k is q_dot^T B[k] q_dot; None: 0),
        ``f(q)`` (m,) (None: 0).  Each is called once per point with q of shape (n,)."""
        rows = _SecondOrderRows(name, A, B, f)
        return replace(cls._make(name, 2, rows, lower, upper, bound, labels), unit=unit)

    @classmethod
    def first_order(cls, name: str, A: Callable[[np.ndarray], np.ndarray], *,
                    lower: float | Sequence[float] | None = None,
                    upper: float | Sequence[float] | None = None,
                    bound: Bound | float | Sequence[float] | None = None,
                    norm: bool = False, labels: Sequence[str] | None = None,
                    unit: str = "") -> "Constraint":
        """x = A(q) q_dot within its bounds (``A(q)``: (m, n)); ``norm``: ||A(q) q_dot|| <=
        ``bound`` (one row, a number)."""
        rows = _FirstOrderRows(name, A)
        return replace(cls._make(name, 1, rows, lower, upper, bound, labels, norm=norm),
                       unit=unit)

    @classmethod
    def cartesian_speed(cls, frame: str, bound: float, *, name: str | None = None
                        ) -> "Constraint":
        """||v|| <= ``bound`` (m/s): the speed of the origin of ``frame`` (a frame of the
        URDF, checked when planning), in the world."""
        return cls._cartesian("speed", frame, bound, name)

    @classmethod
    def cartesian_angular_speed(cls, frame: str, bound: float, *, name: str | None = None
                                ) -> "Constraint":
        """||omega|| <= ``bound`` (rad/s): the angular speed of ``frame`` in the world."""
        return cls._cartesian("angular_speed", frame, bound, name)

    @classmethod
    def cartesian_acceleration(cls, frame: str, bound: float | Sequence[float], *,
                               name: str | None = None) -> "Constraint":
        """|a_x|, |a_y|, |a_z| <= ``bound`` (m/s^2; one number or one per world axis): the
        classical acceleration of the origin of ``frame``, per world axis."""
        return cls._cartesian("acceleration", frame, bound, name)

    # ---------------------------------------------------------------- the pipeline's interface
    @property
    def quantity(self) -> Quantity:
        """The built-in quantity of the same time-derivative order (nominal: it sets the
        re-timing's contact order and says no dynamics are needed)."""
        return Quantity.LINK_VELOCITY if self.order == 1 else Quantity.LINK_ACCELERATION

    @property
    def width(self) -> int:
        return len(self.labels)

    def with_bound(self, bound: Bound) -> "Constraint":
        return replace(self, bound=bound)

    def validated(self, robot: Robot, taken: Sequence[str] = ()) -> "Constraint":
        """Checked against ``robot`` before any solving (typed errors naming the
        constraint): a name of its own, its frame in the model, its bound one per
        component."""
        field_name = f"constraints.{self.name}"
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise InvalidInputError("constraints", "a constraint's name is a word of letters, "
                                    "digits and underscores", value=self.name)
        if self.name in RESERVED_NAMES or self.name in taken:
            raise InvalidInputError(f"{field_name}.name", "the name is taken (a built-in "
                                    "quantity or another constraint)", value=self.name)
        if self.frame is not None:
            frames = [str(f.name) for f in robot.model.frames]
            if self.frame not in frames:
                near = difflib.get_close_matches(self.frame, frames, n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                raise InvalidInputError(f"{field_name}.frame", f"no such frame in "
                                        f"{robot.name}; {hint}frames: {frames}",
                                        value=self.frame)
        b = self.bound.validated(f"{field_name}.bound", list(self.labels))
        if self.norm and np.any(np.asarray(b.lower) > 0):
            raise InvalidInputError(f"{field_name}.bound", "a norm's lower bound must be "
                                    "<= 0 (the norm is never negative)",
                                    value=np.asarray(b.lower).tolist())
        return replace(self, bound=b)

    def coefficients(self, robot: Robot, pd: ProjectedDynamics) -> LinearForm:
        """The canonical form of x at the points of ``pd`` (u-derivatives of q there)."""
        parts = self.rows(robot, pd)
        P = pd.q.shape[0]
        m = self.width
        want = 1 if self.order == 1 else 3
        # a norm takes any number of components; the others one per label
        if len(parts) != want or any(np.ndim(x) != 2 or np.shape(x)[0] != P or
                                     (not self.norm and np.shape(x)[1] != m) for x in parts):
            raise InvalidInputError(f"constraints.{self.name}", f"its functions give "
                                    f"{[list(np.shape(x)[1:]) for x in parts]} values per "
                                    f"point, expected {m} (one per label)", value=self.name)
        C = np.zeros((P, m, len(INDEX)))
        if self.order == 1:
            V = parts[0]
            C[:, :, INDEX["1"]] = np.linalg.norm(V, axis=1, keepdims=True) if self.norm else V
            form = LinearForm(self.quantity, True, C)
        else:
            c0, cb, ca = parts
            C[:, :, INDEX["1"]], C[:, :, INDEX["b"]], C[:, :, INDEX["a1"]] = c0, cb, ca
            form = LinearForm(self.quantity, False, C)
        if not np.all(np.isfinite(C)):
            k = int(np.argwhere(~np.isfinite(C))[0, 0])
            raise InvalidInputError(f"constraints.{self.name}", "its functions give a value "
                                    "that is not finite", value=f"at path point {k}")
        return form

    def limits(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) at the path points s, (len(s), m)."""
        return self.bound.at(np.asarray(s, dtype=float))

    def canonical(self, pd: ProjectedDynamics, robot: Robot,
                  s_of_grid: np.ndarray) -> CanonicalConstraint:
        lo, hi = self.limits(s_of_grid)
        return CanonicalConstraint(self.coefficients(robot, pd), lo, hi, name=self.name,
                                   columns=self.labels)

    # ---------------------------------------------------------------- helpers
    @classmethod
    def _make(cls, name: str, order: int, rows: Rows, lower: object, upper: object,
              bound: object, labels: Sequence[str] | None, *, norm: bool = False
              ) -> "Constraint":
        width = None if labels is None or norm else len(labels)
        b = _bound(name, lower, upper, bound, width=width)
        m = 1 if norm else int(np.atleast_1d(np.asarray(b.lower)).shape[-1])
        if norm:
            arr = np.atleast_1d(np.asarray(b.upper, dtype=float))
            if arr.size != 1 and b.s_table is None:
                raise InvalidInputError(f"constraints.{name}.bound", "a norm has one bound",
                                        value=arr.tolist())
        labs = tuple(labels) if labels is not None else (
            (name,) if m == 1 else tuple(f"{name}[{k}]" for k in range(m)))
        if len(labs) != m:
            raise InvalidInputError(f"constraints.{name}.labels", f"expected {m} labels "
                                    "(one per component)", value=list(labs))
        return cls(name=name, order=order, rows=rows, bound=b, labels=labs, norm=norm)

    @classmethod
    def _cartesian(cls, what: str, frame: str, bound: object, name: str | None
                   ) -> "Constraint":
        if not isinstance(frame, str) or not frame:
            raise InvalidInputError(f"cartesian_{what}.frame", "expected a frame name",
                                    value=frame)
        nm = name or f"cartesian_{what}_{_word(frame)}"
        rows = _FrameRows(what, frame)
        if what == "acceleration":
            b = _bound(nm, None, None, bound, width=3)
            out = cls(name=nm, order=2, rows=rows, bound=b,
                      labels=tuple(f"{frame}.{ax}" for ax in "xyz"))
        else:
            b = _bound(nm, None, None, bound)
            if np.atleast_1d(np.asarray(b.upper)).size != 1:
                raise InvalidInputError(f"constraints.{nm}.bound", "a speed has one bound",
                                        value=np.asarray(b.upper).tolist())
            out = cls(name=nm, order=1, rows=rows, bound=b, labels=(frame,), norm=True)
        unit = {"speed": "m/s", "angular_speed": "rad/s", "acceleration": "m/s^2"}[what]
        return replace(out, frame=frame, kind=f"cartesian_{what}", unit=unit)

    def spec(self) -> dict[str, object]:
        """What the constraint is, as plain data (JSON summaries, NPZ metadata)."""
        return {"name": self.name, "kind": self.kind, "frame": self.frame, "unit": self.unit,
                "order": self.order, "norm": self.norm, "labels": list(self.labels),
                "lower": np.asarray(self.bound.lower).tolist(),
                "upper": np.asarray(self.bound.upper).tolist(),
                "s": None if self.bound.s_table is None else
                np.asarray(self.bound.s_table).tolist()}


@dataclass(frozen=True)
class _SecondOrderRows:
    """The rows of :meth:`Constraint.second_order` (a callable object, picklable when the
    user's functions are: module-level functions, not lambdas)."""

    name: str
    A: Callable[[np.ndarray], np.ndarray]
    B: Callable[[np.ndarray], np.ndarray] | None
    f: Callable[[np.ndarray], np.ndarray] | None

    def __call__(self, robot: Robot, pd: ProjectedDynamics) -> tuple[np.ndarray, ...]:
        P = pd.q.shape[0]
        c0, cb, ca = [], [], []
        for k in range(P):
            q, q1, q2 = pd.q[k], pd.q1[k], pd.q2[k]
            Ak = _call(self.name, "A", self.A, q, 2)
            m = Ak.shape[0]
            Bq = 0.0 if self.B is None else np.einsum(
                "kij,i,j->k", _call(self.name, "B", self.B, q, 3, m), q1, q1)
            fk = np.zeros(m) if self.f is None else _call(self.name, "f", self.f, q, 1, m)
            c0.append(fk)
            cb.append(Ak @ q2 + Bq)
            ca.append(0.5 * (Ak @ q1))
        return tuple(np.asarray(x, dtype=float).reshape(P, -1) for x in (c0, cb, ca))


@dataclass(frozen=True)
class _FirstOrderRows:
    """The rows of :meth:`Constraint.first_order`: V = A(q) q_u per point."""

    name: str
    A: Callable[[np.ndarray], np.ndarray]

    def __call__(self, robot: Robot, pd: ProjectedDynamics) -> tuple[np.ndarray, ...]:
        V = np.array([_call(self.name, "A", self.A, pd.q[k], 2) @ pd.q1[k]
                      for k in range(pd.q.shape[0])], dtype=float)
        return (V.reshape(pd.q.shape[0], -1),)


@dataclass(frozen=True)
class _FrameRows:
    """The rows of a Cartesian constraint on ``frame`` (a picklable callable: a case with
    Cartesian bounds goes to Dask workers as it is)."""

    what: str
    frame: str

    def __call__(self, robot: Robot, pd: ProjectedDynamics) -> tuple[np.ndarray, ...]:
        import pinocchio as pin
        ref = getattr(pin.ReferenceFrame, _WORLD)
        model = robot.model
        data = model.createData()
        fid = model.getFrameId(self.frame)
        P = pd.q.shape[0]
        V, Acc = np.empty((P, 3)), np.empty((P, 3))
        for k in range(P):
            if self.what == "acceleration":
                pin.forwardKinematics(model, data, pd.q[k], pd.q1[k], pd.q2[k])
                Acc[k] = pin.getFrameClassicalAcceleration(model, data, fid, ref).linear
            else:
                pin.forwardKinematics(model, data, pd.q[k], pd.q1[k])
            v = pin.getFrameVelocity(model, data, fid, ref)
            V[k] = v.angular if self.what == "angular_speed" else v.linear
        if self.what == "acceleration":
            return np.zeros((P, 3)), Acc, 0.5 * V
        return (V,)


def _word(frame: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in frame)


def _bound(name: str, lower: object, upper: object, bound: object, width: int | None = None
           ) -> Bound:
    """The constraint's :class:`Bound` from ``bound`` (a Bound, or x: [-x, x]) or both
    ``lower`` and ``upper``; ``width``: the number of components a single number stands
    for."""
    where = f"constraints.{name}.bound"
    if isinstance(bound, Bound):
        if lower is not None or upper is not None:
            raise InvalidInputError(where, "give a bound or lower/upper, not both")
        return bound
    if bound is not None:
        if lower is not None or upper is not None:
            raise InvalidInputError(where, "give a bound or lower/upper, not both")
        try:
            v = np.atleast_1d(np.asarray(bound, dtype=float))
        except (TypeError, ValueError):
            raise InvalidInputError(where, "expected a number or one per component",
                                    value=repr(bound)) from None
        if width is not None and v.size == 1:
            v = np.full(width, float(v[0]))
        if v.ndim != 1 or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise InvalidInputError(where, "a symmetric bound [-x, x] needs finite x > 0",
                                    value=v.tolist())
        return Bound(-v, v)
    if lower is None or upper is None:
        raise InvalidInputError(where, "a constraint needs a symmetric bound, or lower and "
                                "upper (one per component)", value=(lower, upper))
    try:
        lo = np.atleast_1d(np.asarray(lower, dtype=float))
        hi = np.atleast_1d(np.asarray(upper, dtype=float))
    except (TypeError, ValueError):
        raise InvalidInputError(where, "expected numbers", value=(lower, upper)) from None
    if width is not None:
        lo = np.broadcast_to(lo, (width,)) if lo.size == 1 else lo
        hi = np.broadcast_to(hi, (width,)) if hi.size == 1 else hi
    if lo.shape != hi.shape or lo.ndim != 1:
        raise InvalidInputError(where, "lower and upper need one value per component",
                                value=(lo.tolist(), hi.tolist()))
    return Bound(lo.copy(), hi.copy())


def _call(name: str, which: str, fn: Callable[[np.ndarray], np.ndarray], q: np.ndarray,
          ndim: int, rows: int | None = None) -> np.ndarray:
    try:
        out = np.asarray(fn(q.copy()), dtype=float)
    except Exception as exc:        # the user's function: its error, named
        raise InvalidInputError(f"constraints.{name}.{which}", f"raised "
                                f"{type(exc).__name__}: {exc}", value=q.tolist()) from None
    if out.ndim != ndim or out.shape[1:] != (q.size,) * (ndim - 1):
        shape = {1: "(m,)", 2: f"(m, {q.size})", 3: f"(m, {q.size}, {q.size})"}[ndim]
        raise InvalidInputError(f"constraints.{name}.{which}", f"expected an array of shape "
                                f"{shape}", value=list(out.shape))
    if rows is not None and out.shape[0] != rows:
        raise InvalidInputError(f"constraints.{name}.{which}", f"expected {rows} components "
                                f"(as many as A's rows)", value=list(out.shape))
    return out
