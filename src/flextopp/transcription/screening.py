"""Checks before solving: the path's geometry and a necessary condition of feasibility at
every constraint point.

* :func:`check_path` — the path stays within the URDF joint limits and is regular
  (q'(s) != 0, no reversal of the tangent); typed errors name the joint, the limit and s.
* :func:`screen` — at every constraint point, is there any state (b, a1) that satisfies
  every row that depends on (b, a1) only (link velocity and acceleration, motor angle,
  deflection, elastic and rigid torque ...), with b >= 0?  The rows of one point are
  linear in (b, a1): for a given b they leave an interval of a1 whose width, the lowest
  upper bound minus the highest lower bound, is concave in b; its maximum over b (a
  golden-section search, vectorised over the points) says whether the point is feasible.  A point
  where no state exists makes the whole problem infeasible, whatever the motion elsewhere;
  the rows that involve a2, a3 or their products are left to the solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.constraints import CanonicalConstraint
from ..core.monomials import INDEX
from ..errors import PathError
from ..model.robot import Robot
from ..path import Path

__all__ = ["check_path", "screen", "Screened"]

#: samples of the path per grid interval for the geometry checks
PATH_SAMPLES = 8

#: a joint counts as outside its limit beyond this margin (rad or m; round-off of splines
#: that interpolate a waypoint at the limit itself)
LIMIT_MARGIN = 1e-9

#: feasibility tolerance of the screened rows (they are scaled to half-width 1)
SCREEN_TOL = 1e-9
#: golden-section steps on b: the bracket shrinks by 0.618^80 ~ 2e-17 of its width
GOLDEN_STEPS = 80
#: a point counts as infeasible only when the a1-interval is empty by more than this,
#: relative to the size of the a1 bounds: the search ends ~1e-5 short of an unbounded b's
#: optimum, never enough to reject a feasible point
SCREEN_TOL_A1 = 1e-6

_ACC = [INDEX["1"], INDEX["b"], INDEX["a1"]]
_OTHER = [k for k in range(len(INDEX)) if k not in _ACC]


def check_path(robot: Robot, path: Path, N: int, *, joint_limits: bool = True) -> None:
    """Raise :class:`PathError` if the path leaves a finite URDF joint limit (when
    ``joint_limits``) or is singular (q'(s) = 0 or the tangent reverses)."""
    s = np.linspace(0.0, 1.0, PATH_SAMPLES * int(N) + 1)
    q = np.asarray(path(s, 0), dtype=float)
    names = robot.joint_names
    if joint_limits:
        lo, hi = robot.position_limits
        for i in range(robot.n):
            for side, lim, bad in (("lower", lo[i], q[:, i] < lo[i] - LIMIT_MARGIN),
                                   ("upper", hi[i], q[:, i] > hi[i] + LIMIT_MARGIN)):
                if np.isfinite(lim) and abs(lim) < 1e10 and bad.any():
                    k = int(np.flatnonzero(bad)[0])
                    last = int(np.flatnonzero(bad)[-1])
                    raise PathError("path", f"joint leaves its {side} position limit "
                                    f"{lim:.6g} for s in [{s[k]:.4g}, {s[last]:.4g}] (first at "
                                    f"s = {s[k]:.4g}); pass check_joint_limits=False "
                                    f"(case file: plan.check_joint_limits = false) to plan "
                                    f"anyway", joint=names[i], value=float(q[k, i]))
    d = np.asarray(path(s, 1), dtype=float)
    norm = np.linalg.norm(d, axis=1)
    scale = float(norm.max())
    if scale == 0.0:
        raise PathError("path", "the path does not move (q'(s) = 0 everywhere)")
    tiny = norm < 1e-8 * scale
    rev = np.flatnonzero(np.einsum("ij,ij->i", d[:-1], d[1:]) < 0)
    if tiny.any() or rev.size:
        k = int(np.flatnonzero(tiny)[0]) if tiny.any() else int(rev[0])
        if not tiny.any():
            k = k if norm[k] <= norm[k + 1] else k + 1
        raise PathError("path", f"the path is singular near s = {s[k]:.4g}: q'(s) vanishes "
                        f"(|q'| = {norm[k]:.3g}, max {scale:.3g}) or the direction of motion "
                        f"reverses there; split it into two paths at that point",
                        value=float(s[k]))


@dataclass(frozen=True)
class Screened:
    """Where the screen failed: the row, joint, the range of points and the row's value at
    rest there."""

    constraint: CanonicalConstraint
    joint: int
    first: int
    last: int
    value: float


def _rows(canon: list[CanonicalConstraint]) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                       list[tuple[int, int]]]:
    """The screened rows: (E, R, 3) coefficients of (1, b, a1), (E, R) lower and upper
    bounds, and the (constraint, joint) of each row.  A velocity-level row c0 sqrt(b) with
    0 in its bounds becomes the linear row c0^2 b <= max bound^2."""
    cs, los, his, who = [], [], [], []
    for ci, c in enumerate(canon):
        C, lo, hi = c.scaled()
        other = np.any(C[:, :, _OTHER] != 0, axis=(0, 2))       # (n,) at any point
        for j in range(C.shape[1]):
            if c.form.sqrt_b:
                if other[j] or np.any(C[:, j, 1:] != 0):
                    continue
                c0 = C[:, j, 0]
                top = np.where((lo[:, j] <= 0) & (hi[:, j] >= 0),
                               np.where(c0 >= 0, hi[:, j], -lo[:, j]) ** 2, np.inf)
                coef = np.zeros((C.shape[0], 3))
                coef[:, 1] = c0 ** 2
                # rescaled so the row reads b c0^2 / top <= 1
                sc = np.where(np.isfinite(top) & (top > 0), top, 1.0)
                cs.append(coef / sc[:, None])
                los.append(np.full(C.shape[0], -np.inf))
                his.append(np.where(np.isfinite(top), top / sc, np.inf))
            else:
                if other[j]:
                    continue
                cs.append(C[:, j, _ACC])
                los.append(lo[:, j])
                his.append(hi[:, j])
            who.append((ci, j))
    if not cs:
        E = canon[0].lower.shape[0] if canon else 0
        return np.zeros((E, 0, 3)), np.zeros((E, 0)), np.zeros((E, 0)), []
    return np.stack(cs, axis=1), np.stack(los, axis=1), np.stack(his, axis=1), who


def screen(canon: list[CanonicalConstraint]) -> Screened | None:
    """The first range of constraint points where no (b >= 0, a1) satisfies the rows that
    depend on (b, a1) only, or None (see the module docstring)."""
    C, lo, hi, who = _rows(canon)
    E, R = lo.shape
    if R == 0:
        return None
    c0, cb, ca = C[:, :, 0], C[:, :, 1], C[:, :, 2]
    # every side of every row as  p + q b + r a1 >= 0
    P = np.concatenate([c0 - lo, hi - c0], axis=1)
    Q = np.concatenate([cb, -cb], axis=1)
    Rc = np.concatenate([ca, -ca], axis=1)
    fin = np.isfinite(P)
    P, Q, Rc = (np.where(fin, X, 0.0) for X in (P, Q, Rc))
    # sides free of a1 bound b: an interval [b_lo, b_hi] per point
    free = fin & (Rc == 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cut = -P / Q
    b_lo = np.max(np.where(free & (Q > 0), cut, 0.0), axis=1, initial=0.0)
    b_hi = np.min(np.where(free & (Q < 0), cut, np.inf), axis=1, initial=np.inf)
    bad = np.any(free & (Q == 0) & (P < -SCREEN_TOL), axis=1) | (b_lo > b_hi + SCREEN_TOL)
    # the others bound a1 from below (r > 0) and above (r < 0):  h(b) = min upper - max lower
    # is concave in b; feasible iff max over [b_lo, b_hi] of h >= 0 (golden-section search)
    pos, neg = fin & (Rc > 0), fin & (Rc < 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        A0, A1 = np.where(pos | neg, -P / Rc, 0.0), np.where(pos | neg, -Q / Rc, 0.0)

    def h(b: np.ndarray, k: np.ndarray) -> np.ndarray:
        v = A0[k] + A1[k] * b[:, None]
        return (np.min(np.where(neg[k], v, np.inf), axis=1)
                - np.max(np.where(pos[k], v, -np.inf), axis=1))

    scale = np.maximum(1.0, np.max(np.abs(np.where(pos | neg, A0, 0.0)), axis=1))
    both = np.flatnonzero(pos.any(axis=1) & neg.any(axis=1) & ~bad)
    # most points of a feasible problem admit the slowest state b_lo: search only the others
    k = both[h(b_lo[both], both) < -SCREEN_TOL_A1 * scale[both]]
    if k.size:
        a = b_lo[k].copy()
        d = np.where(np.isfinite(b_hi[k]), b_hi[k], np.maximum(a, 1.0) * 1e12)
        g = 0.5 * (np.sqrt(5.0) - 1.0)
        x1, x2 = d - g * (d - a), a + g * (d - a)
        h1, h2 = h(x1, k), h(x2, k)
        for _ in range(GOLDEN_STEPS):
            left = h1 >= h2                       # the maximum lies in [a, x2]
            d = np.where(left, x2, d)
            a = np.where(left, a, x1)
            x1n = np.where(left, d - g * (d - a), x2)
            x2n = np.where(left, x1, a + g * (d - a))
            x1, x2 = x1n, x2n
            h_new = h(np.where(left, x1, x2), k)
            h1, h2 = np.where(left, h_new, h2), np.where(left, h1, h_new)
        best = np.maximum(np.maximum(h1, h2), np.maximum(h(a, k), h(d, k)))
        bad[k] |= best < -SCREEN_TOL_A1 * scale[k]
    if not bad.any():
        return None
    first = int(np.flatnonzero(bad)[0])
    last = first
    while last + 1 < E and bad[last + 1]:
        last += 1
    # name the row furthest outside its bounds at rest (b = a1 = 0) there, else the row
    # that bounds a1 most tightly
    e = first
    at_rest = np.maximum(lo[e] - c0[e], c0[e] - hi[e])
    r = int(np.argmax(at_rest)) if np.max(at_rest) > 0 else int(np.argmax(np.abs(ca[e])))
    ci, j = who[r]
    c = canon[ci]
    return Screened(c, j, first, last, float(c.form.coeffs[e, j, 0]))
