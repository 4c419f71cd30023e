"""An end-effector curve mapped to joint space by inverse kinematics (Pinocchio)."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from ..errors import IKError, InvalidInputError
from ..model.robot import Robot
from .base import as_waypoints
from .splines import SplinePath

__all__ = ["CartesianPath", "check_q_init"]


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
        pts = as_waypoints("points", pts, 3)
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

