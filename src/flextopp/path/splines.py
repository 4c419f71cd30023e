"""Joint-space paths: a B-spline through waypoints and a straight line."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PathError
from .base import MAX_ORDER, as_waypoints, check_s

if TYPE_CHECKING:  # pragma: no cover
    from scipy.interpolate import BSpline

__all__ = ["SplinePath", "StraightPath"]


@dataclass(frozen=True, eq=False)
class SplinePath:
    """Interpolating B-spline of odd degree (default 7, so q'''' is C^3) through waypoints.

    ``knots_s`` are the path coordinates of the waypoints (strictly increasing, from 0 to 1);
    by default they follow the cumulative chord length in joint space.  End conditions are
    not-a-knot (SciPy's default), so the ends need no extra data.
    """

    waypoints: np.ndarray
    knots_s: np.ndarray | None = None
    degree: int = 7

    def __post_init__(self) -> None:
        if self.degree not in (5, 7, 9):
            raise PathError("degree", "spline degree must be 5, 7 or 9 (q'''' continuous)",
                            value=self.degree)
        w = as_waypoints("waypoints", self.waypoints, None)
        if w.shape[0] < self.degree + 1:
            raise PathError("waypoints", f"a degree-{self.degree} interpolating spline needs "
                            f"at least {self.degree + 1} waypoints", value=w.shape[0])
        if self.knots_s is None:
            seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
            if np.any(seg <= 0):
                raise PathError("waypoints", "consecutive waypoints coincide",
                                value=int(np.argmin(seg)))
            u = np.concatenate([[0.0], np.cumsum(seg)])
            u /= u[-1]
        else:
            u = np.asarray(self.knots_s, dtype=float)
            if u.shape != (w.shape[0],) or not np.all(np.isfinite(u)):
                raise PathError("knots_s", "expected one finite coordinate per waypoint",
                                value=u.shape)
            if abs(u[0]) > 1e-12 or abs(u[-1] - 1) > 1e-12 or np.any(np.diff(u) <= 0):
                raise PathError("knots_s", "must increase strictly from 0 to 1",
                                value=u.tolist())
        object.__setattr__(self, "waypoints", w)
        object.__setattr__(self, "knots_s", u)
        # (imported here: scipy.interpolate costs ~0.4 s to import, and a plan on a
        # straight line or a re-timed plan of its own never needs it)
        from scipy.interpolate import make_interp_spline
        spl = make_interp_spline(u, w, k=self.degree)
        object.__setattr__(self, "_spl", [spl.derivative(k) if k else spl
                                          for k in range(MAX_ORDER + 1)])

    @property
    def n(self) -> int:
        return int(self.waypoints.shape[1])

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        s = check_s(s, order)
        spl: "BSpline" = self._spl[order]  # type: ignore[attr-defined]
        return np.asarray(spl(s))


@dataclass(frozen=True, eq=False)
class StraightPath:
    """The segment q(s) = q_start + s (q_end - q_start) in joint space."""

    q_start: np.ndarray
    q_end: np.ndarray

    def __post_init__(self) -> None:
        a = as_waypoints("q_start", np.atleast_2d(self.q_start), None)[0]
        b = as_waypoints("q_end", np.atleast_2d(self.q_end), a.size)[0]
        if np.allclose(a, b, rtol=0, atol=1e-12):
            raise PathError("q_end", "start and end configurations coincide", value=b.tolist())
        object.__setattr__(self, "q_start", a)
        object.__setattr__(self, "q_end", b)

    @property
    def n(self) -> int:
        return int(self.q_start.size)

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        s = check_s(s, order)
        d = self.q_end - self.q_start
        if order == 0:
            return self.q_start[None, :] + s[:, None] * d[None, :]
        if order == 1:
            return np.repeat(d[None, :], s.size, axis=0)
        return np.zeros((s.size, self.n))

