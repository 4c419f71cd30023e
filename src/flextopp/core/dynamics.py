"""Stage 3 of the pipeline: path-projected rigid dynamics (docs/formulation.md §2).

For a path q(s) the elastic torque along any motion s(t) is::

    tau_e = m(s) s'' + c(s) s'^2 + g(s),
    m = M(q) q',   c = M(q) q'' + C(q, q') q',   g = G(q)

and the planners need m, c, g and their first and second s-derivatives.

How the derivatives are computed.  At each grid point s_j we take the degree-4 Taylor
polynomial of the path, Q(e) = sum_k q^(k)(s_j) e^k / k!, which matches q up to its fourth
derivative.  The functions m, c, g composed with Q are analytic in e and their first two
derivatives at e = 0 equal m', m'', c', c'', g', g'' (these involve path derivatives up to
order 4 only).  They are obtained by a 7-point central difference in e of batched Pinocchio
RNEA evaluations.  Because Q is a polynomial, the stencil never leaves the path's domain and
never straddles a spline knot, so the only errors are the O(h^6) truncation and round-off;
``h`` is chosen per point so that the stencil moves the configuration by about 0.05 rad,
which gives about 1e-10 relative accuracy (checked against analytic Pinocchio derivatives and
an automatic-differentiation reference in the tests).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..path.base import Path, check_s, evaluate_jet
from ..model.robot import Robot

__all__ = ["ProjectedDynamics", "project_dynamics", "project_dynamics_sampled", "path_jet",
           "take_dynamics", "rescaled_dynamics"]

# 7-point central-difference weights (offsets -3..3) for the first and second derivative,
# both exact for polynomials of degree <= 6 (truncation O(h^6)).
_OFFSETS = np.arange(-3, 4, dtype=float)
_W1 = np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / 60.0
_W2 = np.array([2.0, -27.0, 270.0, -490.0, 270.0, -27.0, 2.0]) / 180.0
_STENCIL_MOTION = 0.05  # rad: configuration change across the stencil (round-off vs truncation)

#: the stencils: offsets, weights of the first and second derivative, and the motion from the
#: centre to the outermost point (rad).  7 points: truncation O(h^6), ~1e-10 relative (the
#: transcription, sampling).  3 points: truncation h^2 f(3)/6 and h^2 f(4)/12 with a
#: motion of 2e-3 rad, ~1e-6 relative and
#: round-off ~1e-11, at 9 RNEA evaluations a point instead of 21: the dense verification,
#: whose tolerance is 0.5 %
STENCILS = {
    7: (_OFFSETS, _W1, _W2, _STENCIL_MOTION),
    3: (np.array([-1.0, 0.0, 1.0]), np.array([-0.5, 0.0, 0.5]), np.array([1.0, -2.0, 1.0]),
        2e-3),
}


@dataclass(frozen=True)
class ProjectedDynamics:
    """Path-projected quantities on a grid; every array has shape (len(s), n)."""

    s: np.ndarray
    q: np.ndarray       #: q(s) and its s-derivatives q1..q4
    q1: np.ndarray
    q2: np.ndarray
    q3: np.ndarray
    q4: np.ndarray
    m: np.ndarray
    m1: np.ndarray      #: m'
    m2: np.ndarray      #: m''
    c: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    g: np.ndarray
    g1: np.ndarray
    g2: np.ndarray
    #: (len(s), 3): the path's own coordinate and its first two derivatives in this grid's
    #: (a re-timed path's s = phi(u)); only for a robot whose preset follows the path
    #: (:attr:`Robot.scheduled`), else None
    coord: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.q.shape[1])


def coordinate_jet(path: Path, x: np.ndarray) -> np.ndarray:
    """(len(x), 3): the base path's coordinate s at the points x of ``path`` and ds/dx,
    d2s/dx2 (through a re-timing's phi; x itself on a path that is no re-timing)."""
    x = np.asarray(x, dtype=float)
    phi = getattr(path, "phi", None)
    if phi is None:
        return np.stack([x, np.ones_like(x), np.zeros_like(x)], axis=1)
    inner = coordinate_jet(getattr(path, "base"), phi(x))            # (a re-timing of a re-timing)
    f1, f2 = phi(x, 1), phi(x, 2)
    return np.stack([inner[:, 0], inner[:, 1] * f1,
                     inner[:, 2] * f1 ** 2 + inner[:, 1] * f2], axis=1)


def _coord(robot: Robot, path: Path, s: np.ndarray) -> np.ndarray | None:
    return coordinate_jet(path, s) if robot.scheduled else None


def take_dynamics(a: ProjectedDynamics, b: ProjectedDynamics | None,
                  index: np.ndarray) -> ProjectedDynamics:
    """The points ``index`` of ``a`` followed by ``b`` (indices from len(a.s) on are b's;
    ``b`` None: of ``a`` alone)."""
    if b is None:
        vals: dict[str, Any] = {f.name: (None if getattr(a, f.name) is None else
                                         getattr(a, f.name)[index])
                                for f in fields(ProjectedDynamics)}
        return ProjectedDynamics(**vals)
    vals = {f.name: (None if getattr(a, f.name) is None else
                     np.concatenate([getattr(a, f.name), getattr(b, f.name)])[index])
            for f in fields(ProjectedDynamics)}
    return ProjectedDynamics(**vals)


#: the power of the coordinate's scale in each derivative of the projected dynamics: a
#: coordinate v with u = u_t + x_t v has d/dv = x_t d/du, and m = M q', c = M q'' + C(q, q') q'
#: carry one and two derivatives of q themselves
_SCALE_POWERS = {"q": 0, "q1": 1, "q2": 2, "q3": 3, "q4": 4, "m": 1, "m1": 2, "m2": 3,
                 "c": 2, "c1": 3, "c2": 4, "g": 0, "g1": 1, "g2": 2}


def rescaled_dynamics(pd: ProjectedDynamics, x_t: float, v: np.ndarray
                      ) -> ProjectedDynamics | None:
    """The projected dynamics of the same points in the coordinate v = (u - u_t) / x_t (the
    remainder of a re-timed path, :class:`flextopp.path.states.RemainderRetiming`): every
    u-derivative times x_t to its order (:data:`_SCALE_POWERS`), at the points ``v``; None
    when ``pd`` has a preset's coordinate (a schedule is of one whole path)."""
    if pd.coord is not None:
        return None
    vals = {k: getattr(pd, k) * x_t ** p for k, p in _SCALE_POWERS.items()}
    return ProjectedDynamics(s=np.asarray(v, dtype=float), **vals)


def _check(robot: Robot, path: Path, s: np.ndarray) -> np.ndarray:
    s = check_s(s)
    if path.n != robot.n:
        from ..errors import PathError
        raise PathError("path", f"path has {path.n} joints, robot {robot.name} has {robot.n}",
                        value=path.n)
    return s


def path_jet(robot: Robot, path: Path, s: np.ndarray) -> ProjectedDynamics:
    """The path's jet q, q', ..., q(4) at ``s`` without dynamics (m, c, g and their
    derivatives are NaN): all that the kinematic quantities
    (:data:`flextopp.core.quantities.KINEMATIC`) need, at no RNEA evaluation."""
    s = _check(robot, path, s)
    jet = evaluate_jet(path, s)
    nan = np.full(jet[0].shape, np.nan)
    nan.setflags(write=False)
    return ProjectedDynamics(s=s, q=jet[0], q1=jet[1], q2=jet[2], q3=jet[3], q4=jet[4],
                             m=nan, m1=nan, m2=nan, c=nan, c1=nan, c2=nan,
                             g=nan, g1=nan, g2=nan, coord=_coord(robot, path, s))


def project_dynamics(robot: Robot, path: Path, s: np.ndarray, *,
                     stencil: int = 7) -> ProjectedDynamics:
    """Evaluate m, c, g and their first two s-derivatives at the points ``s`` (``stencil``:
    7 or 3 points, see :data:`STENCILS`)."""
    offsets, w1, w2, motion = STENCILS[stencil]
    P = offsets.size
    mid = P // 2
    s = _check(robot, path, s)
    jet = evaluate_jet(path, s)                     # (5, N, n)
    N, n = s.size, robot.n
    # step per point: the stencil moves Q by about _STENCIL_MOTION rad
    scale = np.max(np.stack([np.abs(jet[k]).max(axis=1) ** (1.0 / k) for k in range(1, 5)]),
                   axis=0)
    h = motion / (offsets[-1] * np.maximum(scale, 1e-3))            # (N,)
    e = h[:, None] * offsets[None, :]                               # (N, P)
    # Taylor polynomial Q(e) and its first two derivatives, shape (N, P, n)
    fact = np.array([1.0, 1.0, 2.0, 6.0, 24.0])
    Q = sum(jet[k][:, None, :] * (e[:, :, None] ** k) / fact[k] for k in range(5))
    Q1 = sum(jet[k][:, None, :] * (e[:, :, None] ** (k - 1)) / fact[k - 1] for k in range(1, 5))
    Q2 = sum(jet[k][:, None, :] * (e[:, :, None] ** (k - 2)) / fact[k - 2] for k in range(2, 5))
    # (np.asarray: the sums are arrays, not sum()'s start value 0)
    Qf, Q1f, Q2f = (np.asarray(x).reshape(N * P, n) for x in (Q, Q1, Q2))
    zero = np.zeros_like(Qf)
    # one batched RNEA call for the three functions at every stencil point
    tau = robot.rnea_batch(np.concatenate([Qf, Qf, Qf]), np.concatenate([zero, zero, Q1f]),
                           np.concatenate([zero, Q1f, Q2f])).reshape(3, N, P, n)
    g_st = tau[0]
    m_st = tau[1] - g_st
    c_st = tau[2] - g_st

    def d1(f: np.ndarray) -> np.ndarray:
        return np.einsum("k,jki->ji", w1, f) / h[:, None]

    def d2(f: np.ndarray) -> np.ndarray:
        return np.einsum("k,jki->ji", w2, f) / h[:, None] ** 2

    return ProjectedDynamics(
        s=s, q=jet[0], q1=jet[1], q2=jet[2], q3=jet[3], q4=jet[4],
        m=m_st[:, mid], m1=d1(m_st), m2=d2(m_st),
        c=c_st[:, mid], c1=d1(c_st), c2=d2(c_st),
        g=g_st[:, mid], g1=d1(g_st), g2=d2(g_st), coord=_coord(robot, path, s))


# 5-point central differences (offsets -2..2) of the first and second derivative: exact for
# polynomials of degree <= 4, truncation h^4 f(5)/30 and h^4 f(6)/90
_W1_5 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
_W2_5 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0


#: the largest spacing at which :func:`project_dynamics_sampled` differences neighbouring
#: points: the truncation delta^4 f(6)/90 grows as delta^4, measured <= 2.8e-6 relative at
#: delta = 1/300 (the transcription's interior at N = 150); at N = 12 (delta = 1/24) it was
#: ~1e-2 and a plan exceeded its bound by 1 %
MAX_SAMPLED_SPACING = 1.0 / 250


def project_dynamics_sampled(robot: Robot, path: Path, s: np.ndarray,
                             fallback: int = 3) -> ProjectedDynamics:
    """m, c, g and their first two derivatives at the increasing points ``s``, the
    derivatives from 5-point differences of the values at the neighbouring points themselves
    (3 RNEA evaluations a point instead of the stencil's 9 or 21).  Points whose four
    neighbours are not equally spaced (the two at each end, and those next to a change of
    spacing), or spaced more than MAX_SAMPLED_SPACING apart, take the ``fallback`` stencil of
    :func:`project_dynamics` (3 or 7 points).  With a spacing delta the truncation is
    delta^4 f(6)/90: at delta <= 1e-3 in the re-timed coordinate ~1e-9 relative, round-off
    ~1e-16 / delta^2 ~ 1e-10 (checked against the 7-point stencil in tests/test_layers.py)."""
    s = _check(robot, path, s)
    N, n = s.size, robot.n
    d = np.diff(s)
    if N and np.any(d <= 0):
        raise ValueError("points must be strictly increasing")
    ok = np.zeros(N, dtype=bool)
    if N >= 5:
        win = np.stack([d[k:N - 4 + k] for k in range(4)])            # spacings of a window
        ok[2:N - 2] = ((np.ptp(win, axis=0) <= 1e-9 * win.mean(axis=0))
                       & (win.max(axis=0) <= MAX_SAMPLED_SPACING))
    if not ok.any():      # no point can be differenced (scattered points, a coarse grid)
        return project_dynamics(robot, path, s, stencil=fallback)
    jet = evaluate_jet(path, s)
    zero = np.zeros((N, n))
    tau = robot.rnea_batch(np.concatenate([jet[0]] * 3), np.concatenate([zero, zero, jet[1]]),
                           np.concatenate([zero, jet[1], jet[2]])).reshape(3, N, n)
    F = np.stack([tau[1] - tau[0], tau[2] - tau[0], tau[0]])         # m, c, g: (3, N, n)
    D1, D2 = np.zeros_like(F), np.zeros_like(F)
    # (N >= 5 here: a point can be differenced.)  The 5-point differences at every interior
    # point from shifted views, kept at the points whose windows are equally spaced, the
    # others from the stencil below
    h = d[2:N - 2, None]
    views = [F[:, k:N - 4 + k] for k in range(5)]
    D1[:, 2:N - 2] = sum(w * f for w, f in zip(_W1_5, views) if w) / h
    D2[:, 2:N - 2] = sum(w * f for w, f in zip(_W2_5, views)) / h ** 2
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(("m", "c", "g")):
        out[name], out[name + "1"], out[name + "2"] = F[i], D1[i], D2[i]
    rest = np.flatnonzero(~ok)
    if rest.size:
        st = project_dynamics(robot, path, s[rest], stencil=fallback)
        for k in ("m1", "m2", "c1", "c2", "g1", "g2"):
            out[k][rest] = getattr(st, k)
    return ProjectedDynamics(s=s, q=jet[0], q1=jet[1], q2=jet[2], q3=jet[3], q4=jet[4],
                             coord=_coord(robot, path, s), **out)
