"""Antagonistic pairs (variable-stiffness actuators of the qbmove kind): two motors per
joint, each coupled to the link by its own spring, at a stiffness preset
(docs/formulation.md §7.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import InvalidInputError

from .springs import QBMOVE_A, QBMOVE_K, SinhSpring, Spring, inverse_jet, newton_inverse

__all__ = ["AntagonisticPair", "PresetSchedule", "PairHolding"]


@dataclass(frozen=True)
class PresetSchedule:
    """A stiffness preset that changes along the path: p(s) through the points
    (``s``, ``p``), the C^2 cubic spline through them (not-a-knot; a line through two, a
    parabola through three).  ``s`` increases strictly from 0 to 1, every p is >= 0 (rad).
    Tuples, so that a schedule is hashable (a solver's structure key)."""

    s: tuple[float, ...]
    p: tuple[float, ...]
    _spline: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        try:
            s = np.asarray(self.s, dtype=float).ravel()
            p = np.asarray(self.p, dtype=float).ravel()
        except (TypeError, ValueError):
            raise InvalidInputError("robot.spring.preset", "a schedule is numbers s and p",
                                    value=(self.s, self.p)) from None
        if s.size < 2 or s.size != p.size:
            raise InvalidInputError("robot.spring.preset.s", "a schedule needs as many s as "
                                    "p, at least two", value=(s.size, p.size))
        if not np.all(np.isfinite(s)) or abs(s[0]) > 1e-12 or abs(s[-1] - 1) > 1e-12 \
                or not np.all(np.diff(s) > 0):
            raise InvalidInputError("robot.spring.preset.s", "must increase strictly from "
                                    "0 to 1", value=s.tolist())
        bad = np.flatnonzero(~np.isfinite(p) | (p < 0))
        if bad.size:
            raise InvalidInputError("robot.spring.preset.p", f"must be non-negative numbers "
                                    f"(rad); at s = {s[bad[0]]:g}", value=float(p[bad[0]]))
        object.__setattr__(self, "s", tuple(float(v) for v in s))
        object.__setattr__(self, "p", tuple(float(v) for v in p))
        # the spline between the points too (it can undershoot a table's least value)
        x = np.unique(np.concatenate([np.linspace(a, b, 33) for a, b in zip(s[:-1], s[1:])]))
        v = self(x)
        if np.min(v) < 0:
            k = int(np.argmin(v))
            raise InvalidInputError("robot.spring.preset.p", f"the spline through the points "
                                    f"is negative at s = {x[k]:.4g}: add points there",
                                    value=float(v[k]))

    def jet(self, s: np.ndarray, order: int = 2) -> np.ndarray:
        """p and its s-derivatives up to ``order`` at ``s``: (order + 1, len(s))."""
        sp = self._spline
        if sp is None:
            from scipy.interpolate import CubicSpline   # (only a scheduled preset needs it)
            sp = CubicSpline(np.array(self.s), np.array(self.p))
            object.__setattr__(self, "_spline", sp)
        x = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        return np.stack([sp(x, k) for k in range(order + 1)])

    def __call__(self, s: np.ndarray) -> np.ndarray:
        return self.jet(s, 0)[0]

    @property
    def constant(self) -> bool:
        return max(self.p) == min(self.p)


@dataclass(frozen=True)
class PairHolding:
    """k cosh(a x) of the sinh law k sinh(a x): with a scheduled preset p(s) a pair's motor
    torque is B theta_i'' + tau_e / 2 +- sinh(a p) k cosh(a x~), x~ = h~(tau_e / cosh(a p)),
    h~ the inverse of 2 k sinh(a x) (docs/formulation.md §7.2); this is the w0 term's
    function of x~ (its side's sign is in the weight)."""

    k: float
    a: float

    @property
    def pair(self) -> "PairHolding":
        return self

    side = 0

    def jet_from(self, h: np.ndarray, order: int = 2) -> np.ndarray:
        """k cosh(a h(E)) and its E-derivatives from h and its derivatives at E."""
        k, a = self.k, self.a
        out = np.empty((order + 1,) + np.shape(h[0]))
        ch, sh = np.cosh(a * h[0]), np.sinh(a * h[0])
        out[0] = k * ch
        if order >= 1:
            out[1] = k * a * sh * h[1]
        if order >= 2:
            out[2] = k * a * a * ch * h[1] ** 2 + k * a * sh * h[2]
        return out

    def motor_expr(self, x: Any, side: int) -> Any:
        import casadi as ca
        return self.k * ca.cosh(self.a * x)


@dataclass(frozen=True)
class AntagonisticPair(Spring):
    """A variable-stiffness actuator of the qbmove kind: two motors per joint, each coupled
    to the link by its own spring phi (``spring``, a law of x_i = theta_i - q), the motors
    at theta_{1,2} = theta_eq +- ``preset``.  Seen from the link it is one spring of
    x = theta_eq - q, psi(x) = phi(x + p) + phi(x - p) (for phi = k sinh(a x):
    2 k cosh(a p) sinh(a x), whose inverse is closed); the robot then has two motor columns
    for this joint (:attr:`Robot.motor_names`), motor i with torque
    B theta_i'' + phi(theta_i - q)."""

    spring: Spring
    preset: float                       #: p, rad (with a schedule: p at s = 0)
    #: p(s) along the path instead of a constant (the sinh law only; docs/formulation.md §7.2)
    schedule: PresetSchedule | None = None
    kind: str = field(default="pair", init=False)
    _link: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.spring, Spring) or isinstance(self.spring, AntagonisticPair):
            raise InvalidInputError("robot.spring.spring", "expected the law of one of the "
                                    "pair's springs", value=type(self.spring).__name__)
        p = float(self.preset)
        if not math.isfinite(p) or p < 0:
            raise InvalidInputError("robot.spring.preset", "must be a non-negative number "
                                    "(rad)", value=self.preset)
        if self.schedule is not None:
            if not isinstance(self.schedule, PresetSchedule):
                raise InvalidInputError("robot.spring.preset", "expected a PresetSchedule",
                                        value=type(self.schedule).__name__)
            if not isinstance(self.spring, SinhSpring):
                raise InvalidInputError("robot.spring.preset", "a preset that changes along "
                                        "the path needs the sinh law (vsa, qbmove)",
                                        value=self.spring.kind)
            p = self.schedule.p[0]
        object.__setattr__(self, "preset", p)
        if isinstance(self.spring, SinhSpring):
            sp = self.spring
            link: Spring | None = SinhSpring(2.0 * sp.gain * math.cosh(sp.rate * p), sp.rate)
        else:
            link = None
        object.__setattr__(self, "_link", link)

    @classmethod
    def qbmove(cls, preset: float, k: float = QBMOVE_K, a: float = QBMOVE_A
               ) -> "AntagonisticPair":
        """The qbmove's pair (docs/reference-robots.md): springs k sinh(a x_i)."""
        return cls(SinhSpring(k, a), preset)

    @classmethod
    def scheduled(cls, spring: Spring, s: Sequence[float] | np.ndarray,
                  p: Sequence[float] | np.ndarray) -> "AntagonisticPair":
        """A pair whose preset follows p(s) through the points (s, p) (PresetSchedule)."""
        return cls(spring, float(np.asarray(p, dtype=float).ravel()[0]),
                   PresetSchedule(tuple(float(v) for v in np.asarray(s, float).ravel()),
                              tuple(float(v) for v in np.asarray(p, float).ravel())))

    def at_preset(self, p: float) -> "AntagonisticPair":
        """The same pair at the constant preset p."""
        return AntagonisticPair(self.spring, float(p))

    def preset_at(self, s: np.ndarray) -> np.ndarray:
        """The preset at the path points s (the constant one, or the schedule's)."""
        s = np.asarray(s, dtype=float)
        if self.schedule is None:
            return np.full(s.shape, self.preset)
        return self.schedule(s)

    @property
    def motors(self) -> int:
        return 2

    def psi(self, x: np.ndarray, order: int = 0) -> np.ndarray:
        if self._link is not None:
            return self._link.psi(x, order)
        x = np.asarray(x, dtype=float)
        p = self.preset
        return self.spring.psi(x + p, order) + self.spring.psi(x - p, order)

    def psi_expr(self, x: Any, order: int = 0) -> Any:
        if self._link is not None:
            return self._link.psi_expr(x, order)
        p = self.preset
        return self.spring.psi_expr(x + p, order) + self.spring.psi_expr(x - p, order)

    def energy(self, x: np.ndarray) -> np.ndarray:
        """Both springs' energy less their energy at x = 0 (the preset's own)."""
        x = np.asarray(x, dtype=float)
        p, e = self.preset, self.spring.energy
        return e(x + p) + e(x - p) - (e(np.array(p)) + e(np.array(-p)))

    def inverse_expr(self, tau: Any, order: int = 0) -> Any:
        return None if self._link is None else self._link.inverse_expr(tau, order)

    def scaled(self, factor: float) -> "AntagonisticPair":
        return AntagonisticPair(self.spring.scaled(factor), self.preset, self.schedule)

    def inverse(self, tau: np.ndarray) -> np.ndarray:
        if self._link is not None:
            return self._link.inverse(tau)
        return newton_inverse(self, np.asarray(tau, dtype=float))

    def jet(self, tau: np.ndarray, order: int = 4) -> np.ndarray:
        if self._link is not None:
            return self._link.jet(tau, order)
        return inverse_jet(self, np.asarray(tau, dtype=float), order)

    def offset(self, side: int) -> float:
        """theta_i - theta_eq of motor ``side`` (+1: motor 1, -1: motor 2)."""
        return side * self.preset

    def motor_torque(self, x: np.ndarray, side: int) -> np.ndarray:
        """phi(x + side p): the spring torque of motor ``side`` at x = theta_eq - q."""
        return self.spring.psi(np.asarray(x, dtype=float) + side * self.preset)

    def motor_jet(self, tau: np.ndarray, side: int, order: int = 2) -> np.ndarray:
        """sigma(tau) = phi(h(tau) + side p), the spring torque of motor ``side`` at the
        link's elastic torque tau, and its derivatives up to ``order`` (<= 2):
        sigma' = phi'(.) h', sigma'' = phi''(.) h'^2 + phi'(.) h''."""
        return self.motor_jet_from(self.jet(tau, min(order, 2)), side, order)

    def motor_jet_from(self, h: np.ndarray, side: int, order: int = 2) -> np.ndarray:
        """:meth:`motor_jet` from h and its derivatives at tau (``h[:order + 1]``)."""
        y = h[0] + side * self.preset
        out = np.empty((order + 1,) + np.shape(h[0]))
        out[0] = self.spring.psi(y)
        if order >= 1:
            d1 = self.spring.psi(y, 1)
            out[1] = d1 * h[1]
        if order >= 2:
            out[2] = self.spring.psi(y, 2) * h[1] ** 2 + d1 * h[2]
        return out

    def motor_expr(self, x: Any, side: int) -> Any:
        """phi(x + side p) for a CasADi expression x = theta_eq - q (the IPOPT NLP)."""
        return self.spring.psi_expr(x + side * self.preset, 0)

    def describe(self) -> str:
        each = self.spring.describe().split(" (K at rest")[0]
        if self.schedule is not None:
            return (f"antagonistic pair, two motors at +-p(s) rad, p from {min(self.schedule.p):g}"
                    f" to {max(self.schedule.p):g} along the path, each spring {each}")
        return (f"antagonistic pair, two motors at +-{self.preset:g} rad, each spring "
                f"{each} (K at rest {self.rest_stiffness:g} N*m/rad)")

    def to_spec(self) -> dict[str, Any]:
        sp = self.spring
        preset: Any = (self.preset if self.schedule is None else
                       {"s": list(self.schedule.s), "p": list(self.schedule.p)})
        if isinstance(sp, SinhSpring):
            return {"law": "vsa", "k": sp.gain, "a": sp.rate, "preset": preset}
        return {"law": "pair", "spring": sp.to_spec(), "preset": self.preset}


