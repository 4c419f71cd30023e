"""Stage 2 of the pipeline: the geometric path q(s), s in [0, 1].

Any object that follows :class:`Path` works: it has ``n`` (number of joints) and
``__call__(s, order)`` returning the ``order``-th s-derivative of q at the points ``s``
as an array of shape ``(len(s), n)``, for ``order`` in 0..4.  The planners need q'''' to
be continuous (it enters the motor torque), so splines are of degree >= 5.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np
import pinocchio as pin
from scipy.interpolate import BSpline, make_interp_spline

from .errors import IKError, InvalidInputError, PathError
from .robot import Robot

__all__ = ["Path", "SplinePath", "StraightPath", "CartesianPath", "check_s", "evaluate_jet"]

MAX_ORDER = 4


@runtime_checkable
class Path(Protocol):
    """A C^4 path q(s) on s in [0, 1]."""

    n: int

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:  # pragma: no cover
        ...


def check_s(s: np.ndarray | Sequence[float] | float, order: int = 0) -> np.ndarray:
    """Validate path coordinates and derivative order; returns a 1-D float array."""
    arr = np.atleast_1d(np.asarray(s, dtype=float))
    if arr.ndim != 1:
        raise PathError("s", "expected a 1-D array of path coordinates", value=arr.shape)
    if not np.all(np.isfinite(arr)):
        raise PathError("s", "path coordinate is not finite",
                        value=float(arr[~np.isfinite(arr)][0]))
    tol = 1e-12  # round-off of grids built as j / N
    bad = (arr < -tol) | (arr > 1 + tol)
    if np.any(bad):
        raise PathError("s", "path coordinate outside [0, 1]", value=float(arr[bad][0]))
    if order not in range(MAX_ORDER + 1):
        raise PathError("order", f"derivative order must be 0..{MAX_ORDER}", value=order)
    return np.clip(arr, 0.0, 1.0)


def evaluate_jet(path: Path, s: np.ndarray) -> np.ndarray:
    """q and its first four s-derivatives, shape (5, len(s), n)."""
    out = np.stack([np.asarray(path(s, k), dtype=float) for k in range(MAX_ORDER + 1)])
    if out.shape[1:] != (len(s), path.n):
        raise PathError("path", f"path returned shape {out.shape[1:]}, expected "
                        f"{(len(s), path.n)}")
    if not np.all(np.isfinite(out)):
        raise PathError("path", "path returned non-finite values")
    return out


def _as_waypoints(field: str, waypoints: np.ndarray | Sequence[Sequence[float]],
                  n: int | None) -> np.ndarray:
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2:
        raise PathError(field, "expected a 2-D array (points x joints)", value=w.shape)
    if n is not None and w.shape[1] != n:
        raise PathError(field, f"expected {n} columns (one per joint), got {w.shape[1]}",
                        value=w.shape)
    bad = np.argwhere(~np.isfinite(w))
    if bad.size:
        i, j = bad[0]
        raise PathError(field, f"waypoint {i} is not finite", joint=int(j), value=float(w[i, j]))
    return w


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
        w = _as_waypoints("waypoints", self.waypoints, None)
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
        spl = make_interp_spline(u, w, k=self.degree)
        object.__setattr__(self, "_spl", [spl.derivative(k) if k else spl
                                          for k in range(MAX_ORDER + 1)])

    @property
    def n(self) -> int:  # type: ignore[override]
        return int(self.waypoints.shape[1])

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        s = check_s(s, order)
        spl: BSpline = self._spl[order]  # type: ignore[attr-defined]
        return np.asarray(spl(s))


@dataclass(frozen=True, eq=False)
class StraightPath:
    """The segment q(s) = q_start + s (q_end - q_start) in joint space."""

    q_start: np.ndarray
    q_end: np.ndarray

    def __post_init__(self) -> None:
        a = _as_waypoints("q_start", np.atleast_2d(self.q_start), None)[0]
        b = _as_waypoints("q_end", np.atleast_2d(self.q_end), a.size)[0]
        if np.allclose(a, b, rtol=0, atol=1e-12):
            raise PathError("q_end", "start and end configurations coincide", value=b.tolist())
        object.__setattr__(self, "q_start", a)
        object.__setattr__(self, "q_end", b)

    @property
    def n(self) -> int:  # type: ignore[override]
        return int(self.q_start.size)

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        s = check_s(s, order)
        d = self.q_end - self.q_start
        if order == 0:
            return self.q_start[None, :] + s[:, None] * d[None, :]
        if order == 1:
            return np.repeat(d[None, :], s.size, axis=0)
        return np.zeros((s.size, self.n))


class CartesianPath:
    """An end-effector position curve mapped to joint space by inverse kinematics.

    ``points`` are Cartesian positions (m, world frame) of ``frame`` along the curve, in
    order, or ``curve`` is a callable ``u -> (len(u), 3)`` sampled at ``samples`` points.
    Each point is solved by damped least squares (Pinocchio kinematics and frame Jacobians),
    warm-started from the previous one; ``axes`` selects the Cartesian components that are
    constrained (e.g. ``(0, 1)`` for a planar arm).  The joint solutions are then
    interpolated by a :class:`SplinePath` (degree 7, chord-length knots).
    """

    def __init__(self, robot: Robot, frame: str, *,
                 points: np.ndarray | Sequence[Sequence[float]] | None = None,
                 curve: Callable[[np.ndarray], np.ndarray] | None = None,
                 samples: int = 41, q_init: Sequence[float] | None = None,
                 axes: Sequence[int] = (0, 1, 2), tol: float = 1e-10,
                 max_iter: int = 200, degree: int = 7) -> None:
        if not robot.model.existFrame(frame):
            raise InvalidInputError("frame", "no such frame in the robot model", value=frame)
        if (points is None) == (curve is None):
            raise InvalidInputError("points", "give exactly one of points or curve")
        if curve is not None:
            pts = np.asarray(curve(np.linspace(0.0, 1.0, int(samples))), dtype=float)
        else:
            pts = np.asarray(points, dtype=float)
        pts = _as_waypoints("points", pts, 3)
        axes_t = tuple(int(a) for a in axes)
        if not axes_t or any(a not in (0, 1, 2) for a in axes_t):
            raise InvalidInputError("axes", "axes must be a subset of (0, 1, 2)", value=axes)
        self.robot = robot
        self.frame = frame
        self.points = pts
        model = robot.model
        data = model.createData()
        fid = model.getFrameId(frame)
        q = (pin.neutral(model) if q_init is None
             else check_q_init(q_init, robot))
        sols = []
        for k, target in enumerate(pts):
            q = _solve_ik(model, data, fid, q, target, axes_t, tol, max_iter)
            if q is None:
                raise IKError("points", f"inverse kinematics did not converge at Cartesian "
                              f"point {k} of {len(pts)}", value=target.tolist())
            sols.append(q.copy())
        self.joint_waypoints = np.array(sols)
        self._spline = SplinePath(self.joint_waypoints, degree=degree)

    @property
    def n(self) -> int:
        return self._spline.n

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        return self._spline(s, order)


def check_q_init(q_init: Sequence[float], robot: Robot) -> np.ndarray:
    q = np.asarray(q_init, dtype=float)
    if q.shape != (robot.n,) or not np.all(np.isfinite(q)):
        raise InvalidInputError("q_init", f"expected {robot.n} finite joint values",
                                value=np.asarray(q_init).tolist())
    return q


def _solve_ik(model: pin.Model, data: pin.Data, fid: int, q0: np.ndarray, target: np.ndarray,
              axes: tuple[int, ...], tol: float, max_iter: int) -> np.ndarray | None:
    """Position-only damped-least-squares IK; None when it does not converge."""
    q = q0.copy()
    damping = 1e-6
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        err = (target - data.oMf[fid].translation)[list(axes)]
        if np.linalg.norm(err) < tol:
            return q
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3][list(axes)]
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(len(axes)), err)
        q = pin.integrate(model, q, dq)
    return None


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
