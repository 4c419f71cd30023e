"""The NLP data of one planning problem: inputs validated, the re-timed path, the grid, the
constraint sampling points and the canonical constraints there (:class:`Transcription`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Iterable

import numpy as np

from ..core.constraints import (Bounds, CanonicalConstraint, Constraint, Method,
                                constraints_for, method_quantities)
from ..core.dynamics import project_dynamics
from ..core.monomials import FACTORS, INDEX
from ..core.quantities import Quantity, evaluate
from ..errors import InvalidInputError, PathError
from ..model.robot import Robot
from ..options import PlanOptions
from ..path import EndClusteredPath, Path, check_s
from .quartic import Grid
from .screening import check_path

__all__ = ["Transcription", "transcribe", "TIME_DERIVATIVE_ORDER", "eval_points",
           "scaled_constraints"]


#: highest time derivative of q each quantity involves; the largest over the bounded ones is
#: the end contact order p of the re-timed path.  The first p - 1 derivatives of s vanish at
#: both ends; a quantity of order p may jump there, as the link acceleration does in R (and
#: the motor velocity when it is bounded without the motor torque): for such a bound set the
#: infimum of T is only approached with that jump, and docs/formulation.md §4's end conditions
#: on the higher derivatives cost no time in the limit
TIME_DERIVATIVE_ORDER = {
    Quantity.LINK_VELOCITY: 1, Quantity.LINK_ACCELERATION: 2, Quantity.LINK_JERK: 3,
    Quantity.LINK_SNAP: 4, Quantity.ELASTIC_TORQUE: 2, Quantity.ELASTIC_DEFLECTION: 2,
    Quantity.MOTOR_ANGLE: 2, Quantity.MOTOR_VELOCITY: 3, Quantity.MOTOR_ACCELERATION: 4,
    Quantity.MOTOR_TORQUE: 4, Quantity.RIGID_TORQUE: 2,
}



#: the range searched for the constant start b = kappa: u' from 1e-20 to 1e20 per second
KAPPA_MIN, KAPPA_MAX = 1e-40, 1e40


def eval_points(grid: Grid, opts: PlanOptions, extra: np.ndarray | None = None) -> np.ndarray:
    pts = [grid.u] + ([grid.midpoints()] if opts.midpoints else [])
    K, S = min(opts.end_intervals, grid.N // 4), opts.end_points
    for j in list(range(K)) + list(range(grid.N - K, grid.N)):
        pts.append(grid.u[j] + grid.h[j] * np.arange(1, S) / S)
    if extra is not None:
        pts.append(extra)
    return np.unique(np.round(np.concatenate(pts), 14))


def _canonical(robot: Robot, path: EndClusteredPath, cons: list[Constraint],
               u: np.ndarray) -> list[CanonicalConstraint]:
    pd = project_dynamics(robot, path, u)
    s = path.phi(u)              # bounds tabulated in s are read at the original coordinate
    return [c.canonical(pd, robot, s) for c in cons]



def _constant_guess(canon: list[CanonicalConstraint], u: np.ndarray) -> float:
    """Largest kappa with b = kappa, a = 0 feasible everywhere (0 if none in
    [KAPPA_MIN, KAPPA_MAX]).  The search starts at 1 and moves by factors of 4, then bisects
    geometrically to 1e-12 relative: the result scales exactly with the units of the bounds
    (bounds of a time-scaled problem give kappa times the square of the scale)."""
    # with b = k constant and a = 0 a row is C_1 + C_b k + C_bb k^2 (times sqrt(k) for a
    # velocity-level row): the three coefficient arrays are all the search needs
    rows = [(c.form.coeffs[:, :, INDEX["1"]], c.form.coeffs[:, :, INDEX["b"]],
             c.form.coeffs[:, :, INDEX["b*b"]], c.form.sqrt_b, c.lower, c.upper)
            for c in canon]

    def feasible(k: float) -> bool:
        for c0, c1, c2, sq, lo, hi in rows:
            v = c0 + k * (c1 + k * c2)
            if sq:
                v = v * np.sqrt(k)
            if not (np.all(v >= lo) and np.all(v <= hi)):
                return False
        return True

    k = 1.0
    if feasible(k):
        while k < KAPPA_MAX and feasible(4.0 * k):
            k *= 4.0
        if k >= KAPPA_MAX:
            return KAPPA_MAX
    else:
        while k > KAPPA_MIN and not feasible(k):
            k /= 4.0
        if k <= KAPPA_MIN:
            return 0.0
    lo, hi = k, 4.0 * k
    for _ in range(40):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return float(lo)


@dataclass
class Transcription:
    """The NLP data of one planning problem: validated inputs, the re-timed path, the grid,
    the constraint sampling points u and the canonical constraints there."""

    robot: Robot
    bounds: Bounds
    method: Method
    options: PlanOptions
    constraints: list[Constraint]
    path: EndClusteredPath
    grid: Grid
    u: np.ndarray
    canon: list[CanonicalConstraint]
    #: time.perf_counter() by which every solve of this problem must end (options.time_limit
    #: after transcription)
    deadline: float = float("inf")

    @property
    def s(self) -> np.ndarray:
        return self.path.phi(self.u)

    def resample(self, extra_u: np.ndarray | None) -> "Transcription":
        """The same problem constrained also at ``extra_u``."""
        u = eval_points(self.grid, self.options, extra_u)
        return replace(self, u=u, canon=_canonical(self.robot, self.path, self.constraints, u))

    @cached_property
    def _kappa(self) -> float:
        return _constant_guess(self.canon, self.u)

    def kappa(self) -> float:
        """The largest constant b(u) with every bound satisfied (:func:`_constant_guess`)."""
        return self._kappa

    def time_scale(self) -> float:
        """The unit of b in which the solvers see the problem: kappa, so that the scaled
        b~ = b / kappa is of order one (1 when no constant b is feasible)."""
        k = self.kappa()
        return k if k > 0 else 1.0

    def constant_guess(self) -> np.ndarray:
        """The feasible start: b(u) = 0.9 kappa, a = w = 0."""
        z = np.zeros(self.grid.n_z)
        k = self.kappa()
        z[: self.grid.N + 1] = 0.9 * k if k > 0 else 1e-6
        return z


def scaled_constraints(canon: list[CanonicalConstraint], scale: float
                       ) -> list[CanonicalConstraint]:
    """The rows for the state b~ = b / scale (and a~ = a / scale): the coefficient of a
    monomial of degree d times scale^d, a velocity-level row's times sqrt(scale) more.
    Their values, and so the bounds, are unchanged."""
    if scale == 1.0:
        return canon
    f = np.array([float(scale) ** len(fac) for fac in FACTORS])
    out = []
    for c in canon:
        C = c.form.coeffs * f * (np.sqrt(scale) if c.form.sqrt_b else 1.0)
        out.append(replace(c, form=replace(c.form, coeffs=C)))
    return out


def transcribe(robot: Robot, path: Path, bounds: Bounds, method: Method | str = Method.ED, *,
               extra: Iterable[Quantity | str] = (),
               options: PlanOptions | None = None) -> Transcription:
    """Validate the inputs (typed errors) and build the problem's :class:`Transcription`."""
    t0 = time.perf_counter()
    opts = (options or PlanOptions()).validated()
    method = Method.parse(method)
    if not isinstance(robot, Robot):
        raise InvalidInputError("robot", "expected a flextopp Robot", value=type(robot).__name__)
    if not isinstance(path, Path):
        raise PathError("path", "object does not follow the Path protocol (n, __call__(s, "
                        "order))", value=type(path).__name__)
    if path.n != robot.n:
        raise PathError("path", f"path has {path.n} joints, robot {robot.name} has {robot.n}",
                        value=path.n)
    check_s(np.array([0.0, 1.0]))
    check_path(robot, path, opts.intervals, joint_limits=opts.check_joint_limits)
    bounds = bounds.validated(robot)
    try:
        extra_q = [Quantity(q) for q in extra]
    except ValueError as exc:
        raise InvalidInputError("extra", f"unknown quantity; known: "
                                f"{[q.value for q in Quantity]}", value=list(extra)) from exc
    quantities = tuple(dict.fromkeys(method_quantities(method, bounds) + tuple(extra_q)))
    cons = constraints_for(quantities, bounds)
    order = max(TIME_DERIVATIVE_ORDER[c.quantity] for c in cons)
    rpath = EndClusteredPath(path, order)
    grid = Grid.uniform(opts.intervals)
    u = eval_points(grid, opts)
    return Transcription(robot=robot, bounds=bounds, method=method, options=opts,
                         constraints=cons, path=rpath, grid=grid, u=u,
                         canon=_canonical(robot, rpath, cons, u),
                         deadline=t0 + opts.time_limit)

