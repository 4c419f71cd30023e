"""The end-clustered re-timing u -> s = phi(u) of a path (docs/method.md)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Sequence

import numpy as np

from ..errors import PathError
from .base import MAX_ORDER, Path, check_s

__all__ = ["EndClusteredPath", "horner"]


class EndClusteredPath:
    """The path re-timed by a smooth map: q~(u) = q(phi(u)), u in [0, 1].

    ``phi`` is the polynomial with phi(0) = 0, phi(1) = 1 and, for a rest-to-rest motion,
    phi' proportional to u^(p-1) (1-u)^(p-1): its first p-1 derivatives vanish at both
    ends.  A rest-to-rest motion whose highest bounded derivative has order p starts like
    s ~ t^p, so u = phi^-1(s) grows
    like t and u' = sqrt(b~) stays finite and positive at the ends: the end singularities of
    b(s) (b ~ s^(3/2) for finite snap) and of T = int ds / sqrt(b) disappear, and the
    end conditions hold by construction (q~' = ... = q~^(p-1) = 0 at the ends: the first
    p - 1 time derivatives of s vanish there).
    The geometric path, and so the optimal duration, are unchanged.

    An end in motion (a boundary state with s_dot > 0) has contact order 1 instead:
    phi' ~ phi_r' + (1 - phi_r) P0(u) + phi_r P1(1 - u), with phi_r the rest map (the
    smoothstep of order p) and P0, P1 polynomials of degree < p - 1 (``start_poly``,
    ``end_poly``; empty at an end at rest).  Near u = 0, phi' = P0(u) + u^(p-1) / B(p, p) +
    O(u^p) (before normalisation): P0 sets phi', phi'', phi''' at the end, so that the
    boundary state's motion s(t) = s0 + s_dot t + s_ddot t^2 / 2 + s_dddot t^3 / 6 + ... is
    phi(c t) with u' = c constant (docs/method.md §11).
    """

    def __init__(self, base: Path, order: int, *, start_poly: Sequence[float] = (),
                 end_poly: Sequence[float] = ()) -> None:
        if order not in (1, 2, 3, 4):
            raise PathError("order", "contact order must be 1..4", value=order)
        polys = []
        for name, c in (("start_poly", start_poly), ("end_poly", end_poly)):
            arr = np.asarray(c, dtype=float).ravel()
            if not np.all(np.isfinite(arr)) or arr.size > MAX_ORDER:
                raise PathError(name, "expected at most 4 finite coefficients", value=c)
            polys.append(tuple(float(x) for x in arr) if np.any(arr != 0) else ())
        self.base = base
        self.order = order
        #: P0 (powers of u) and P1 (powers of 1 - u) of the ends in motion; () at rest
        self.start_poly, self.end_poly = polys
        #: P0(0), P1(0): phi' at the ends before normalisation, 0 at an end at rest
        self.start_speed = self.start_poly[0] if self.start_poly else 0.0
        self.end_speed = self.end_poly[0] if self.end_poly else 0.0
        #: contact order at u = 0 and u = 1: ``order`` at rest, 1 in motion (phi' != 0)
        self.start_order = order if self.start_speed == 0 else 1
        self.end_order = order if self.end_speed == 0 else 1
        self._phi, self._rev = _maps(order, self.start_poly, self.end_poly)

    @property
    def n(self) -> int:
        return self.base.n

    def phi(self, u: np.ndarray, order: int = 0) -> np.ndarray:
        """s = phi(u) and its u-derivatives."""
        u = np.asarray(u, dtype=float)
        if order == 0:
            # phi(1 - u) = 1 - phi(u): evaluate near 1 through the symmetry, so phi(1) is 1
            # exactly, not 1 - round-off
            return np.where(u <= 0.5, self._phi[0](u), 1.0 - self._rev(1.0 - u))
        return self._phi[order](u)

    def __call__(self, u: np.ndarray, order: int = 0) -> np.ndarray:
        u = check_s(u, order)
        return self._compose(u, order)[order]

    def jet(self, u: np.ndarray) -> np.ndarray:
        """q~ and its first four u-derivatives, shape (5, len(u), n): phi and the base
        path evaluated once for all orders (:func:`flextopp.path.evaluate_jet`)."""
        return np.stack(self._compose(check_s(u), MAX_ORDER))

    def _compose(self, u: np.ndarray, order: int) -> list[np.ndarray]:
        """The u-derivatives 0..order of q(phi(u)) (Faa di Bruno)."""
        s = self.phi(u)
        f = [s[:, None]] + [self.phi(u, k)[:, None] for k in range(1, order + 1)]
        d = [self.base(s, k) for k in range(order + 1)]
        out = [d[0]]
        if order >= 1:
            out.append(d[1] * f[1])
        if order >= 2:
            out.append(d[2] * f[1] ** 2 + d[1] * f[2])
        if order >= 3:
            out.append(d[3] * f[1] ** 3 + 3 * d[2] * f[1] * f[2] + d[1] * f[3])
        if order >= 4:
            out.append(d[4] * f[1] ** 4 + 6 * d[3] * f[1] ** 2 * f[2]
                       + d[2] * (3 * f[2] ** 2 + 4 * f[1] * f[3]) + d[1] * f[4])
        return out


class _Horner:
    """A polynomial (coefficients in increasing powers, ``coef``) evaluated by Horner's
    rule: numpy's ``Polynomial.__call__`` without its domain map and per-call set-up (the
    same multiplications and additions in the same order, so the same values to the
    bit; the re-timing is evaluated a hundred times a plan)."""

    __slots__ = ("coef", "_c")

    def __init__(self, coef: np.ndarray) -> None:
        self.coef = np.asarray(coef, dtype=float)
        self._c = [float(c) for c in self.coef[::-1]]

    def __call__(self, x: Any) -> Any:
        c = self._c
        y = c[0] + x * 0
        for ci in c[1:]:
            y = ci + y * x
        return y


def horner(p: Any) -> _Horner:
    """numpy's polynomial ``p`` as a :class:`_Horner`."""
    # (the maps are built with numpy's default domain and window, so its call maps x to
    # 0 + 1 x = x: nothing to reproduce)
    assert np.array_equal(p.domain, [-1, 1]) and np.array_equal(p.window, [-1, 1])
    return _Horner(p.coef)


@lru_cache(maxsize=64)
def _maps(order: int, start_poly: tuple[float, ...], end_poly: tuple[float, ...]
          ) -> tuple[list[Any], Any]:
    """phi and its derivatives up to MAX_ORDER, and 1 - phi(1 - v), as polynomials (built
    once per contact order and pair of end polynomials: every transcription of a
    rest-to-rest plan shares them; they are never modified)."""
    from numpy.polynomial import Polynomial as P
    dphi = P([0.0, 1.0]) ** (order - 1) * P([1.0, -1.0]) ** (order - 1)
    if start_poly or end_poly:
        rest = dphi.integ()
        dphi = dphi / rest(1.0)                  # the rest map's phi', integral 1
        rest = rest / rest(1.0)                  # and its phi, the smoothstep S
        p0 = P(list(start_poly) or [0.0])
        p1 = P(list(end_poly) or [0.0])(P([1.0, -1.0]))
        dphi = dphi + (1.0 - rest) * p0 + rest * p1
    phi = dphi.integ()
    phi = phi / phi(1.0)
    derivs = [phi.deriv(k) if k else phi for k in range(MAX_ORDER + 1)]
    # 1 - phi(1 - v), to evaluate phi near u = 1 without round-off (phi(1) = 1 exactly);
    # phi itself when phi is symmetric
    rev = P([1.0]) - phi(P([1.0, -1.0]))
    rev.coef[0] = 0.0                  # 1 - phi(1) = 0 exactly, not round-off
    return [horner(d) for d in derivs], horner(phi if start_poly == end_poly else rev)
