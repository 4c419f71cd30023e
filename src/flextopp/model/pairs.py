"""Antagonistic pairs (variable-stiffness actuators of the qbmove kind): two motors per
joint, each coupled to the link by its own spring, at a stiffness preset
(docs/formulation.md §7.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InvalidInputError

from .springs import QBMOVE_A, QBMOVE_K, SinhSpring, Spring, inverse_jet, newton_inverse

__all__ = ["AntagonisticPair"]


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
    preset: float                       #: p, rad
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
        return AntagonisticPair(self.spring.scaled(factor), self.preset)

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
        return (f"antagonistic pair, two motors at +-{self.preset:g} rad, each spring "
                f"{each} (K at rest {self.rest_stiffness:g} N*m/rad)")

    def to_spec(self) -> dict[str, Any]:
        sp = self.spring
        if isinstance(sp, SinhSpring):
            return {"law": "vsa", "k": sp.gain, "a": sp.rate, "preset": self.preset}
        return {"law": "pair", "spring": sp.to_spec(), "preset": self.preset}


