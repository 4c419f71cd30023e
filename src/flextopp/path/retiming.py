"""The end-clustered re-timing u -> s = phi(u) of a path (docs/method.md)."""

from __future__ import annotations

import numpy as np

from ..errors import PathError
from .base import MAX_ORDER, Path, check_s

__all__ = ["EndClusteredPath"]


class EndClusteredPath:
    """The path re-timed by a smooth map: q~(u) = q(phi(u)), u in [0, 1].

    ``phi`` is the polynomial with phi(0) = 0, phi(1) = 1 and phi' proportional to
    u^(p-1) (1-u)^(p-1): its first p-1 derivatives vanish at both ends.  A rest-to-rest motion
    whose highest bounded derivative has order p starts like s ~ t^p, so u = phi^-1(s) grows
    like t and u' = sqrt(b~) stays finite and positive at the ends: the end singularities of
    b(s) (b ~ s^(3/2) for finite snap) and of T = int ds / sqrt(b) disappear, and the
    end conditions hold by construction (q~' = ... = q~^(p-1) = 0 at the ends: the first
    p - 1 time derivatives of s vanish there).
    The geometric path, and so the optimal duration, are unchanged.
    """

    def __init__(self, base: Path, order: int) -> None:
        if order not in (1, 2, 3, 4):
            raise PathError("order", "contact order must be 1..4", value=order)
        from numpy.polynomial import Polynomial as P
        self.base = base
        self.order = order
        dphi = P([0.0, 1.0]) ** (order - 1) * P([1.0, -1.0]) ** (order - 1)
        phi = dphi.integ()
        phi = phi / phi(1.0)
        self._phi = [phi.deriv(k) if k else phi for k in range(MAX_ORDER + 1)]

    @property
    def n(self) -> int:
        return self.base.n

    def phi(self, u: np.ndarray, order: int = 0) -> np.ndarray:
        """s = phi(u) and its u-derivatives."""
        u = np.asarray(u, dtype=float)
        if order == 0:
            # phi(1 - u) = 1 - phi(u): evaluate near 1 through the symmetry, so phi(1) is 1
            # exactly, not 1 - round-off
            return np.where(u <= 0.5, self._phi[0](u), 1.0 - self._phi[0](1.0 - u))
        return self._phi[order](u)

    def __call__(self, u: np.ndarray, order: int = 0) -> np.ndarray:
        u = check_s(u, order)
        s = self.phi(u)
        f = [self.phi(u, k)[:, None] for k in range(order + 1)]
        d = [self.base(s, k) for k in range(order + 1)]
        if order == 0:
            return d[0]
        if order == 1:
            return d[1] * f[1]
        if order == 2:
            return d[2] * f[1] ** 2 + d[1] * f[2]
        if order == 3:
            return d[3] * f[1] ** 3 + 3 * d[2] * f[1] * f[2] + d[1] * f[3]
        return (d[4] * f[1] ** 4 + 6 * d[3] * f[1] ** 2 * f[2]
                + d[2] * (3 * f[2] ** 2 + 4 * f[1] * f[3]) + d[1] * f[4])
