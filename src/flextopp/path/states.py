"""Boundary states on the path coordinate, and the remaining part of a path.

* :class:`PathState` — the path speed s_dot and its rates s_ddot, s_dddot at one end of a
  plan (rest: all zero, the default), optionally at a point ``s`` of the path (the start of
  a re-plan from a sampled state, :meth:`flextopp.Plan.state_at`).
* :class:`SubPath` — q restricted to s in [s0, s1] and re-parametrised to [0, 1]; a state
  of the parent path converts to the sub-path's coordinate with :meth:`SubPath.state`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from ..errors import InvalidInputError, PathError
from .base import MAX_ORDER, Path, check_s
from .retiming import EndClusteredPath, horner

__all__ = ["PathState", "RobotState", "SubPath", "REST", "RemainderRetiming"]


@dataclass(frozen=True)
class RobotState:
    """A measured state of the elastic robot: link angles q and rates q_dot (on the path),
    motor angles theta and rates theta_dot (after the gear), q and q_dot one per joint,
    theta and theta_dot one per motor (:attr:`Robot.motor_names`: one per joint, two for a
    joint with an antagonistic pair, its motors at theta_eq +- p).  A plan's
    start (:func:`flextopp.plan`) converts it to the :class:`PathState` it implies
    (:func:`flextopp.transcription.boundary.path_state_from_robot`)."""

    q: np.ndarray
    q_dot: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray


@dataclass(frozen=True)
class PathState:
    """ṡ, s̈, s⃛ at one end of a plan (1/s, 1/s², 1/s³ in the path coordinate s in [0, 1]).

    ``PathState()`` is rest.  ``s`` is where on the path the state holds: 0 for a start, 1
    for an end, anything in [0, 1) for the start of a re-plan (the planner then plans the
    remaining path s in [s, 1], see :func:`flextopp.plan`).  Only the time derivatives below
    the highest order p the bounds involve are imposed (ṡ always at a moving end, s̈ from
    p = 3, s⃛ from p = 4); the others are free, as they are at rest.
    """

    s_dot: float = 0.0
    s_ddot: float = 0.0
    s_dddot: float = 0.0
    s: float | None = None
    #: the motion the state was sampled from (:meth:`flextopp.Plan.state_at`): its path speed
    #: s_dot(s) on the path given to that plan (a
    #: :class:`flextopp.transcription.boundary.SampledMotion`, which also keeps that plan's
    #: b(u) and re-timing); a re-plan from the state is solved on that plan's remainder or
    #: starts its solver from that motion.  Not part of the state: not compared, not shown.
    origin: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False,
                                                               compare=False)

    @property
    def is_rest(self) -> bool:
        return self.s_dot == 0.0 and self.s_ddot == 0.0 and self.s_dddot == 0.0

    def derivatives(self) -> tuple[float, float, float]:
        return (float(self.s_dot), float(self.s_ddot), float(self.s_dddot))

    def validated(self, field: str) -> "PathState":
        """Typed errors for a state the planner cannot take: not numbers, not finite, a
        negative speed, or a speed of zero with a non-zero s̈ or s⃛ (a start from rest that
        is already accelerating: the planner supports rest, or a positive speed)."""
        vals = {}
        for name in ("s_dot", "s_ddot", "s_dddot"):
            v = getattr(self, name)
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise InvalidInputError(f"{field}.{name}", "must be a number",
                                        value=v) from None
            if not math.isfinite(x):
                raise InvalidInputError(f"{field}.{name}", "must be finite", value=x)
            vals[name] = x
        if vals["s_dot"] < 0:
            raise InvalidInputError(f"{field}.s_dot", "the path speed must be >= 0 (the "
                                    "motion runs forward along the path)", value=vals["s_dot"])
        if vals["s_dot"] == 0 and (vals["s_ddot"] != 0 or vals["s_dddot"] != 0):
            raise InvalidInputError(f"{field}.s_ddot", "a state with s_dot = 0 must be rest "
                                    "(s_ddot = s_dddot = 0)",
                                    value=(vals["s_ddot"], vals["s_dddot"]))
        s = self.s
        if s is not None:
            try:
                s = float(s)
            except (TypeError, ValueError):
                raise InvalidInputError(f"{field}.s", "must be a number", value=s) from None
            if not (0.0 <= s <= 1.0):
                raise InvalidInputError(f"{field}.s", "must lie in [0, 1]", value=s)
        return PathState(vals["s_dot"], vals["s_ddot"], vals["s_dddot"], s, self.origin)

    def scaled(self, length: float) -> "PathState":
        """The same motion in a coordinate sigma = (s - s0) / length (every time derivative
        divided by ``length``; without ``s`` and ``origin``, which are of the old
        coordinate)."""
        return PathState(self.s_dot / length, self.s_ddot / length, self.s_dddot / length)


#: rest, the default boundary state
REST = PathState()


@dataclass(frozen=True, eq=False)
class SubPath:
    """q(s0 + (s1 - s0) sigma), sigma in [0, 1]: the part [s0, s1] of ``base``."""

    base: Path
    s0: float
    s1: float = 1.0

    def __post_init__(self) -> None:
        for name in ("s0", "s1"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and 0.0 <= float(v) <= 1.0):
                raise PathError(f"path.{name}", "sub-path bounds must lie in [0, 1]", value=v)
        if not float(self.s1) - float(self.s0) > 1e-9:
            raise PathError("path.s0", "the sub-path is empty (s0 must be below s1)",
                            value=(self.s0, self.s1))

    @property
    def n(self) -> int:
        return int(self.base.n)

    @property
    def length(self) -> float:
        return float(self.s1) - float(self.s0)

    def __call__(self, sigma: np.ndarray, order: int = 0) -> np.ndarray:
        sigma = check_s(sigma, order)
        L = self.length
        s = np.clip(float(self.s0) + L * sigma, 0.0, 1.0)
        return np.asarray(self.base(s, order), dtype=float) * L ** order

    def state(self, state: PathState) -> PathState:
        """A state of the parent path in this sub-path's coordinate (``origin`` kept: it is
        of the parent's coordinate, which :attr:`s0` and :attr:`length` map to)."""
        return replace(state.scaled(self.length), origin=state.origin)

    def __repr__(self) -> str:
        return f"SubPath(s in [{float(self.s0):.6g}, {float(self.s1):.6g}])"



def _at_one_minus(c: np.ndarray) -> np.ndarray:
    """The coefficients of p(1 - v) for p with coefficients ``c``: NumPy's
    ``Polynomial(c)(Polynomial([1, -1]))`` operation by operation (its Horner scheme on
    polynomials: times (1 - v), then plus the next coefficient, trailing zeros trimmed), so
    the same numbers to the last bit (tests/test_replan.py), without the objects' overhead
    (0.36 ms of a re-plan against 19 us)."""
    c = np.asarray(c, dtype=float)
    out = c[-1:].copy()
    for a in c[-2::-1]:
        nxt = np.empty(out.size + 1)
        nxt[0] = out[0]
        nxt[1:-1] = out[1:] - out[:-1]
        nxt[-1] = -out[-1]
        nxt[0] = a + nxt[0]
        k = nxt.size
        while k > 1 and nxt[k - 1] == 0.0:
            k -= 1
        out = nxt[:k]
    return out


class RemainderRetiming(EndClusteredPath):
    """The re-timing of a plan's remainder: the part u in [u_t, 1] of a re-timed path
    ``old`` (its map s = phi(u) on its base), with u = u_t + x_t v, x_t = 1 - u_t, on the
    sub-path from s(u_t) to 1 of the same geometric path (``base``):

        psi(v) = 1 - R(x_t (1 - v)) / R(x_t),   R(x) = 1 - phi(1 - x)

    The motion b(u) of a plan on ``old`` is then, on [u_t, 1], b_v(v) = b(u) / x_t^2: a
    piecewise quartic on the old nodes mapped to v, so that the plan's own continuation is
    exactly a motion of a transcription on this re-timing (docs/method.md §11).  R is the
    old map read from its end u = 1 (1 - phi near 1 without cancellation): x_t of 1e-3 and
    1 - s of 1e-12 keep psi to round-off.  Contact order 1 at v = 0 (psi'(0) > 0), the old
    one at v = 1."""

    def __init__(self, base: Path, old: EndClusteredPath, x_t: float) -> None:
        from numpy.polynomial import Polynomial as P
        # EndClusteredPath keeps 1 - phi(1 - x) (phi itself when phi is symmetric)
        R = P(np.asarray(old._rev.coef, dtype=float))
        r_t = float(R(x_t))
        if not (0.0 < x_t <= 1.0 and r_t > 0.0):
            raise PathError("start.s", "the remainder of the plan is empty", value=x_t)
        coef = np.asarray(R.coef, dtype=float)
        rev = P(coef * x_t ** np.arange(coef.size) / r_t)          # 1 - psi(1 - w)
        rev.coef[0] = 0.0
        phi = P([1.0]) - P(_at_one_minus(rev.coef))
        phi.coef[0] = 0.0                                          # psi(0) = 0 exactly
        self.base = base
        self.order = old.order
        self.start_poly, self.end_poly = (), ()
        self.start_speed, self.end_speed = float(phi.deriv()(0.0)), 0.0
        self.start_order, self.end_order = 1, old.end_order
        self._phi = [horner(phi.deriv(k) if k else phi) for k in range(MAX_ORDER + 1)]
        self._rev = horner(rev)
        #: where the remainder starts on ``old``: u_t = 1 - x_t
        self.x_t = float(x_t)
