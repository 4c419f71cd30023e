"""Elastic characteristics of the joints' springs (docs/formulation.md §7).

A spring maps the angle of the motor relative to the link, x = theta - q (rad, after the
gear), to the elastic torque it exerts on the link, tau_e = psi(x) (N*m); Spong's model is
the linear psi(x) = K x.  Every characteristic here is strictly increasing on the whole
real line, so it has an inverse x = h(tau_e): the motor angle along a path is
theta = q + h(tau_e).  The planner needs h and its first four derivatives (the motor
torque contains h'' and its exact Hessian h''''); they follow from psi's derivatives at
x = h(tau) by the inverse-function rule (:func:`inverse_jet`).

* :class:`LinearSpring`: psi = K x (today's model; every plan with linear springs is
  computed exactly as before).
* :class:`PolynomialSpring`: psi = sum_k c_k x^k, k >= 1 (e.g. cubic hardening
  K x + c3 x^3), increasing on all of R (checked).
* :class:`SinhSpring`: psi = k sinh(a x), the law of the qbmove's springs; an antagonistic
  pair at a fixed stiffness preset p acts as ``SinhSpring.antagonistic(k, a, p)``,
  psi = 2 k cosh(a p) sinh(a x).
* :class:`TabulatedSpring`: a measured curve (x_i, tau_i), strictly increasing,
  interpolated by the C^4 quintic spline through the points (checked increasing between
  them) and continued linearly with the end slopes beyond them (C^1 at the table's ends:
  keep the motion's deflections inside the table, e.g. by a deflection bound).

The inverse is analytic for the linear and sinh laws; otherwise a safeguarded Newton
iteration (bracketed, with bisection when a step leaves the bracket) to
:data:`NEWTON_TOL` relative in x.  Two motors per joint, each with its own spring:
:class:`flextopp.model.pairs.AntagonisticPair`; springs from case-file tables:
:func:`flextopp.model.spring_specs.spring_from_spec`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import InvalidInputError

__all__ = ["Spring", "LinearSpring", "PolynomialSpring", "SinhSpring", "TabulatedSpring",
           "QBMOVE_K", "QBMOVE_A", "check_springs", "inverse_jet", "newton_inverse", "positive",
           "NEWTON_TOL"]

#: the Newton inverse stops when a step changes x by at most this, relative to
#: max(1, |x|) (a few ulps: the rows of the solvers are exact to ~1e-15 relative too)
NEWTON_TOL = 4e-16
_NEWTON_MAX = 100

#: the qbmove's springs, torque k sinh(a x) each (docs/reference-robots.md)
QBMOVE_K = 0.0019           # N*m
QBMOVE_A = 8.9992           # 1/rad


class Spring:
    """The interface every characteristic implements (see the module docstring)."""

    kind: str = "spring"

    def psi(self, x: np.ndarray, order: int = 0) -> np.ndarray:
        """The order-th derivative of psi at x (order 0..4)."""
        raise NotImplementedError

    def psi_expr(self, x: Any, order: int = 0) -> Any:
        """psi^(order)(x) for a CasADi expression x (order 0..2), for the IPOPT NLP."""
        raise NotImplementedError

    def energy(self, x: np.ndarray) -> np.ndarray:
        """The potential energy stored at x, int_0^x psi (J)."""
        raise NotImplementedError

    def inverse_expr(self, tau: Any, order: int = 0) -> Any:
        """h^(order)(tau) (order 0..2) as a CasADi expression where h has a closed form,
        else None (the IPOPT NLP then lifts h(tau) as a variable)."""
        return None

    @property
    def rest_stiffness(self) -> float:
        """psi'(0), N*m/rad."""
        return float(self.psi(np.zeros(1), 1)[0])

    @property
    def is_linear(self) -> bool:
        return False

    @property
    def motors(self) -> int:
        """The motors that drive the joint through this spring (an antagonistic pair: 2)."""
        return 1

    def scaled(self, factor: float) -> "Spring":
        """The spring with every torque multiplied by ``factor`` (> 0)."""
        raise NotImplementedError

    def inverse(self, tau: np.ndarray) -> np.ndarray:
        """x = h(tau), the motor-minus-link angle that gives the elastic torque tau."""
        return newton_inverse(self, np.asarray(tau, dtype=float))

    def guess(self, tau: np.ndarray) -> np.ndarray:
        """A first x for the Newton inverse: tau / psi'(0)."""
        return np.asarray(tau, dtype=float) / self.rest_stiffness

    def jet(self, tau: np.ndarray, order: int = 4) -> np.ndarray:
        """h and its derivatives at tau, shape (order + 1,) + tau.shape."""
        return inverse_jet(self, np.asarray(tau, dtype=float), order)

    def describe(self) -> str:
        raise NotImplementedError

    def to_spec(self) -> dict[str, Any]:
        """The case-file form of this spring ([robot.spring] table of one joint)."""
        raise NotImplementedError


def inverse_jet(spring: Spring, tau: np.ndarray, order: int = 4) -> np.ndarray:
    """(h, h', ..., h^(order)) at tau from psi's derivatives at x = h(tau):
    h' = 1/p1, h'' = -p2 h'^3, h''' = (3 p2^2 - p1 p3) / p1^5,
    h'''' = (10 p1 p2 p3 - p1^2 p4 - 15 p2^3) / p1^7 (p_k = psi^(k)(x))."""
    x = spring.inverse(tau)
    out = np.empty((order + 1,) + x.shape)
    out[0] = x
    if order == 0:
        return out
    p = [spring.psi(x, k) for k in range(1, order + 1)]
    r = 1.0 / p[0]
    out[1] = r
    if order >= 2:
        out[2] = -p[1] * r ** 3
    if order >= 3:
        out[3] = (3.0 * p[1] ** 2 - p[0] * p[2]) * r ** 5
    if order >= 4:
        out[4] = (10.0 * p[0] * p[1] * p[2] - p[0] ** 2 * p[3] - 15.0 * p[1] ** 3) * r ** 7
    return out


def newton_inverse(spring: Spring, tau: np.ndarray) -> np.ndarray:
    """Safeguarded Newton for psi(x) = tau, elementwise, from ``spring.guess(tau)``: every
    iterate tightens the bracket [lo, hi] (psi(lo) <= tau <= psi(hi), found from the signs
    of the residuals, psi being increasing), a step that would leave a known bracket is
    replaced by its midpoint; it stops when no step moves x by more than NEWTON_TOL
    relative.  From the guesses below it takes 3-6 steps."""
    t = np.asarray(tau, dtype=float)
    flat = t.ravel()
    if not np.all(np.isfinite(flat)):
        raise InvalidInputError("elastic_torque", "torque is not finite",
                                value=float(flat[~np.isfinite(flat)][0]))
    x = spring.guess(flat)
    lo = np.full(flat.shape, -np.inf)
    hi = np.full(flat.shape, np.inf)
    done = np.zeros(flat.shape, dtype=bool)
    for _ in range(_NEWTON_MAX):
        f = spring.psi(x) - flat
        lo = np.where(f <= 0, x, lo)
        hi = np.where(f >= 0, x, hi)
        xn = x - f / spring.psi(x, 1)
        finite = np.isfinite(xn)
        bad = (xn < lo) | (xn > hi) | ~finite
        if bad.any():                # (monotone psi: only where both sides are known)
            mid = 0.5 * (lo + hi)
            xn = np.where(bad & np.isfinite(mid), mid, np.where(bad, x, xn))
        done = (np.abs(xn - x) <= NEWTON_TOL * np.maximum(1.0, np.abs(x))) & (
            finite | np.isfinite(lo + hi))
        x = xn
        if np.all(done):
            break
    # not converged (a non-finite step with a one-sided bracket, or out of steps): NaN, which
    # a solver's line search rejects as it rejects any non-finite row
    return np.where(done, x, np.nan).reshape(t.shape)


def positive(name: str, value: float, joint: str | None) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InvalidInputError(name, "must be a positive finite number", joint=joint,
                                value=value)
    return v


@dataclass(frozen=True)
class LinearSpring(Spring):
    """psi(x) = K x."""

    K: float
    kind: str = field(default="linear", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", positive("robot.spring.stiffness", self.K, None))

    def psi(self, x: np.ndarray, order: int = 0) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if order == 0:
            return self.K * x
        return np.full_like(x, self.K) if order == 1 else np.zeros_like(x)

    def psi_expr(self, x: Any, order: int = 0) -> Any:
        return self.K * x if order == 0 else (self.K + 0 * x if order == 1 else 0 * x)

    def energy(self, x: np.ndarray) -> np.ndarray:
        return 0.5 * self.K * np.asarray(x, dtype=float) ** 2

    def inverse_expr(self, tau: Any, order: int = 0) -> Any:
        return tau / self.K if order == 0 else (1.0 / self.K + 0 * tau if order == 1
                                                else 0 * tau)

    @property
    def rest_stiffness(self) -> float:
        return self.K

    @property
    def is_linear(self) -> bool:
        return True

    def scaled(self, factor: float) -> "LinearSpring":
        return LinearSpring(self.K * factor)

    def inverse(self, tau: np.ndarray) -> np.ndarray:
        return np.asarray(tau, dtype=float) / self.K

    def jet(self, tau: np.ndarray, order: int = 4) -> np.ndarray:
        t = np.asarray(tau, dtype=float)
        out = np.zeros((order + 1,) + t.shape)
        out[0] = t / self.K
        if order >= 1:
            out[1] = 1.0 / self.K
        return out

    def describe(self) -> str:
        return f"linear, K = {self.K:g} N*m/rad"

    def to_spec(self) -> dict[str, Any]:
        return {"law": "linear", "stiffness": self.K}


@dataclass(frozen=True)
class PolynomialSpring(Spring):
    """psi(x) = sum_k coefficients[k - 1] x^k, k = 1..degree (no constant term), strictly
    increasing on all of R: c_1 > 0 and psi' without a real root."""

    coefficients: tuple[float, ...]
    kind: str = field(default="polynomial", init=False)
    _high_first: Any = field(default=None, init=False, repr=False, compare=False)
    _guide: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = tuple(float(v) for v in self.coefficients)
        if not c or not all(math.isfinite(v) for v in c):
            raise InvalidInputError("robot.spring.coefficients", "expected finite numbers "
                                    "c1, c2, ... of psi(x) = c1 x + c2 x^2 + ...",
                                    value=list(self.coefficients))
        while len(c) > 1 and c[-1] == 0.0:
            c = c[:-1]
        if not c[0] > 0:
            raise InvalidInputError("robot.spring.coefficients", "the stiffness at rest c1 "
                                    "must be positive", value=list(c))
        # psi' (even degree, positive leading coefficient) takes its minimum at a real root
        # of psi'': it must stay above 1e-9 c1 there (psi' touching 0 makes h' infinite)
        d = np.polynomial.Polynomial([k * v for k, v in enumerate(c, start=1)])
        shape_ok = len(c) == 1 or (len(c) % 2 == 1 and c[-1] > 0)
        low = np.inf
        if shape_ok and len(c) > 2:
            crit = d.deriv().roots()
            crit = crit[np.abs(crit.imag) <= 1e-7 * np.maximum(1.0, np.abs(crit.real))].real
            low = float(np.min(d(crit))) if crit.size else np.inf
        if not shape_ok or low <= 1e-9 * c[0]:
            raise InvalidInputError("robot.spring.coefficients", "psi(x) must increase on "
                                    "all of R (odd degree, positive leading coefficient, "
                                    "psi' > 0)", value=list(c))
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "_high_first",
                           [self._poly(k).coef[::-1].copy() for k in range(5)])
        xs = np.linspace(-self.GUIDE, self.GUIDE, 257)
        object.__setattr__(self, "_guide", (xs, self.psi(xs)))

    def _poly(self, order: int) -> np.polynomial.Polynomial:
        return np.polynomial.Polynomial((0.0,) + self.coefficients).deriv(order)

    def psi(self, x: np.ndarray, order: int = 0) -> np.ndarray:
        c = self._high_first[order]
        return np.polyval(c, np.asarray(x, dtype=float)) if c.size else \
            np.zeros_like(np.asarray(x, dtype=float))

    def guess(self, tau: np.ndarray) -> np.ndarray:
        """Linear interpolation in a table of psi on [-GUIDE, GUIDE] rad, psi's end slopes
        beyond it (above the root where psi hardens: Newton then descends monotonically)."""
        xs, ts = self._guide
        t = np.asarray(tau, dtype=float)
        x = np.interp(t, ts, xs)
        s0, s1 = (xs[1] - xs[0]) / (ts[1] - ts[0]), (xs[-1] - xs[-2]) / (ts[-1] - ts[-2])
        return np.where(t < ts[0], xs[0] + (t - ts[0]) * s0,
                        np.where(t > ts[-1], xs[-1] + (t - ts[-1]) * s1, x))

    #: half-width of the guide table of the Newton inverse, rad
    GUIDE = 2.0

    def psi_expr(self, x: Any, order: int = 0) -> Any:
        coef = self._poly(order).coef
        out: Any = 0 * x + float(coef[-1])
        for a in coef[-2::-1]:                      # Horner
            out = out * x + float(a)
        return out

    def energy(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self._poly(0).integ()(np.asarray(x, dtype=float)), dtype=float)

    @property
    def rest_stiffness(self) -> float:
        return self.coefficients[0]

    def scaled(self, factor: float) -> "PolynomialSpring":
        return PolynomialSpring(tuple(factor * v for v in self.coefficients))

    def describe(self) -> str:
        terms = " + ".join(f"{v:g} x^{k}" if k > 1 else f"{v:g} x"
                           for k, v in enumerate(self.coefficients, start=1) if v != 0)
        return f"polynomial, tau = {terms} N*m"

    def to_spec(self) -> dict[str, Any]:
        return {"law": "polynomial", "coefficients": list(self.coefficients)}


@dataclass(frozen=True)
class SinhSpring(Spring):
    """psi(x) = gain * sinh(rate * x): stiffness at rest gain * rate."""

    gain: float           #: N*m
    rate: float           #: 1/rad
    kind: str = field(default="sinh", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", positive("robot.spring.gain", self.gain, None))
        object.__setattr__(self, "rate", positive("robot.spring.rate", self.rate, None))

    @classmethod
    def antagonistic(cls, k: float, a: float, preset: float) -> "SinhSpring":
        """Two springs k sinh(a (theta_i - q)) with theta_1,2 = theta_eq +- preset, seen
        from the link: 2 k cosh(a preset) sinh(a (theta_eq - q))."""
        return cls(2.0 * float(k) * math.cosh(float(a) * float(preset)), float(a))

    def psi(self, x: np.ndarray, order: int = 0) -> np.ndarray:
        ax = self.rate * np.asarray(x, dtype=float)
        f = np.sinh(ax) if order % 2 == 0 else np.cosh(ax)
        return self.gain * self.rate ** order * f

    def psi_expr(self, x: Any, order: int = 0) -> Any:
        import casadi as ca
        f = ca.sinh(self.rate * x) if order % 2 == 0 else ca.cosh(self.rate * x)
        return self.gain * self.rate ** order * f

    def energy(self, x: np.ndarray) -> np.ndarray:
        return self.gain / self.rate * (np.cosh(self.rate * np.asarray(x, dtype=float)) - 1.0)

    def inverse_expr(self, tau: Any, order: int = 0) -> Any:
        import casadi as ca
        g, a = self.gain, self.rate
        if order == 0:
            return ca.asinh(tau / g) / a
        r2 = g * g + tau * tau
        return 1.0 / (a * ca.sqrt(r2)) if order == 1 else -tau / (a * r2 * ca.sqrt(r2))

    @property
    def rest_stiffness(self) -> float:
        return self.gain * self.rate

    def scaled(self, factor: float) -> "SinhSpring":
        return SinhSpring(self.gain * factor, self.rate)

    def inverse(self, tau: np.ndarray) -> np.ndarray:
        return np.arcsinh(np.asarray(tau, dtype=float) / self.gain) / self.rate

    def jet(self, tau: np.ndarray, order: int = 4) -> np.ndarray:
        """h = asinh(tau / g) / a and, with r = sqrt(g^2 + tau^2): h1 = 1 / (a r),
        h2 = -tau / (a r^3), h3 = (2 tau^2 - g^2) / (a r^5), h4 = (9 g^2 tau - 6 tau^3) /
        (a r^7) (the k-th derivative hk)."""
        t = np.asarray(tau, dtype=float)
        g, a = self.gain, self.rate
        out = np.empty((order + 1,) + t.shape)
        out[0] = np.arcsinh(t / g) / a
        if order == 0:
            return out
        r2 = g * g + t * t
        w = 1.0 / (a * np.sqrt(r2))                    # 1 / (a r)
        out[1] = w
        ir2 = 1.0 / r2
        if order >= 2:
            out[2] = -t * w * ir2
        if order >= 3:
            out[3] = (2.0 * t * t - g * g) * w * ir2 * ir2
        if order >= 4:
            out[4] = (9.0 * g * g * t - 6.0 * t ** 3) * w * ir2 ** 3
        return out

    def describe(self) -> str:
        return (f"sinh, tau = {self.gain:g} sinh({self.rate:g} x) N*m (K at rest "
                f"{self.rest_stiffness:g} N*m/rad)")

    def to_spec(self) -> dict[str, Any]:
        return {"law": "sinh", "gain": self.gain, "rate": self.rate}


@dataclass(frozen=True)
class TabulatedSpring(Spring):
    """A measured curve: ``deflection`` x_i (theta - q, rad, strictly increasing) and
    ``torque`` tau_i (N*m, strictly increasing), interpolated by the quintic spline through
    the points (C^4; at least 6 points) and continued linearly beyond them."""

    deflection: tuple[float, ...]
    torque: tuple[float, ...]
    kind: str = field(default="table", init=False)
    _spline: Any = field(default=None, init=False, repr=False, compare=False)

    #: psi' is checked positive at this many points per table interval
    CHECK_POINTS = 64

    def __post_init__(self) -> None:
        from scipy.interpolate import make_interp_spline
        x = np.asarray(self.deflection, dtype=float)
        t = np.asarray(self.torque, dtype=float)
        if x.ndim != 1 or x.shape != t.shape or x.size < 6:
            raise InvalidInputError("robot.spring.deflection", "expected two lists of the "
                                    "same length, at least 6 points (a quintic spline)",
                                    value=(np.shape(x), np.shape(t)))
        for name, arr in (("deflection", x), ("torque", t)):
            if not np.all(np.isfinite(arr)):
                raise InvalidInputError(f"robot.spring.{name}", "values must be finite",
                                        value=arr.tolist())
            bad = np.flatnonzero(np.diff(arr) <= 0)
            if bad.size:
                raise InvalidInputError(f"robot.spring.{name}", f"must increase strictly "
                                        f"(point {bad[0] + 1} to {bad[0] + 2})",
                                        value=arr[bad[0]:bad[0] + 2].tolist())
        spl = make_interp_spline(x, t, k=5)
        d = spl.derivative(1)
        for i in range(x.size - 1):
            xs = np.linspace(x[i], x[i + 1], self.CHECK_POINTS)
            if np.any(d(xs) <= 0):
                raise InvalidInputError("robot.spring.torque", f"the quintic spline through "
                                        f"the points decreases between x = {x[i]:g} and "
                                        f"{x[i + 1]:g} rad; give more points there",
                                        value=t[i:i + 2].tolist())
        object.__setattr__(self, "deflection", tuple(x.tolist()))
        object.__setattr__(self, "torque", tuple(t.tolist()))
        object.__setattr__(self, "_spline", [spl] + [spl.derivative(k) for k in range(1, 5)])

    def psi(self, x: np.ndarray, order: int = 0) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        x0, x1 = self.deflection[0], self.deflection[-1]
        inside = np.clip(x, x0, x1)
        val = np.asarray(self._spline[order](inside), dtype=float)
        if order >= 2:
            return np.where((x < x0) | (x > x1), 0.0, val)
        s0, s1 = (float(self._spline[1](v)) for v in (x0, x1))
        if order == 1:
            return np.where(x < x0, s0, np.where(x > x1, s1, val))
        return np.where(x < x0, self.torque[0] + s0 * (x - x0),
                        np.where(x > x1, self.torque[-1] + s1 * (x - x1), val))

    def psi_expr(self, x: Any, order: int = 0) -> Any:
        import casadi as ca
        spl = self._spline[order]
        kts, coef, k = spl.t, spl.c, spl.k
        # the spline as piecewise polynomials (one per knot interval), then the linear ends
        from scipy.interpolate import PPoly
        pp = PPoly.from_spline((kts, coef, k))
        x0, x1 = self.deflection[0], self.deflection[-1]
        out: Any = 0 * x
        xs = ca.fmin(ca.fmax(x, x0), x1)
        for i in range(pp.x.size - 1):
            a, b = float(pp.x[i]), float(pp.x[i + 1])
            if b <= a:
                continue
            poly: Any = 0 * x
            for c in pp.c[:, i]:
                poly = poly * (xs - a) + float(c)
            last = i == pp.x.size - 2 or pp.x[i + 1] >= x1
            inside = ca.logic_and(xs >= a, xs < b) if not last else xs >= a
            out = ca.if_else(inside, poly, out)
            if last:
                break
        if order >= 2:
            return ca.if_else(ca.logic_or(x < x0, x > x1), 0 * x, out)
        s0, s1 = (float(self._spline[1](v)) for v in (x0, x1))
        if order == 1:
            return ca.if_else(x < x0, s0 + 0 * x, ca.if_else(x > x1, s1 + 0 * x, out))
        return ca.if_else(x < x0, self.torque[0] + s0 * (x - x0),
                          ca.if_else(x > x1, self.torque[-1] + s1 * (x - x1), out))

    def energy(self, x: np.ndarray) -> np.ndarray:
        F = self._spline[0].antiderivative()
        x0, x1 = self.deflection[0], self.deflection[-1]
        s0, s1 = (float(self._spline[1](v)) for v in (x0, x1))

        def G(v: np.ndarray) -> np.ndarray:
            lo, hi = np.minimum(v - x0, 0.0), np.maximum(v - x1, 0.0)
            return (F(np.clip(v, x0, x1)) + self.torque[0] * lo + 0.5 * s0 * lo ** 2
                    + self.torque[-1] * hi + 0.5 * s1 * hi ** 2)
        return np.asarray(G(np.asarray(x, dtype=float)) - G(np.zeros(1))[0], dtype=float)

    def guess(self, tau: np.ndarray) -> np.ndarray:
        """Linear interpolation in the table (its end slopes beyond it)."""
        x, t = np.asarray(self.deflection), np.asarray(self.torque)
        tt = np.asarray(tau, dtype=float)
        s0, s1 = (x[1] - x[0]) / (t[1] - t[0]), (x[-1] - x[-2]) / (t[-1] - t[-2])
        return np.where(tt < t[0], x[0] + (tt - t[0]) * s0,
                        np.where(tt > t[-1], x[-1] + (tt - t[-1]) * s1, np.interp(tt, t, x)))

    def scaled(self, factor: float) -> "TabulatedSpring":
        return TabulatedSpring(self.deflection, tuple(factor * v for v in self.torque))

    def describe(self) -> str:
        return (f"table of {len(self.deflection)} points, x in [{self.deflection[0]:g}, "
                f"{self.deflection[-1]:g}] rad (K at rest {self.rest_stiffness:g} N*m/rad)")

    def to_spec(self) -> dict[str, Any]:
        return {"law": "table", "deflection": list(self.deflection),
                "torque": list(self.torque)}


def check_springs(springs: Sequence[Spring], joint_names: Sequence[str]) -> tuple[Spring, ...]:
    """One :class:`Spring` per joint, or InvalidInputError naming the field and joint."""
    out = tuple(springs)
    if len(out) != len(joint_names):
        raise InvalidInputError("robot.springs", f"expected {len(joint_names)} springs (one "
                                f"per joint {list(joint_names)})", value=len(out))
    for s, nm in zip(out, joint_names):
        if not isinstance(s, Spring):
            raise InvalidInputError("robot.springs", "expected a flextopp spring",
                                    joint=nm, value=type(s).__name__)
    return out
