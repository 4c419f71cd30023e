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
from ..core.quantities import LinearForm
from ..errors import PathError
from ..model.robot import Robot
from ..path import Path

__all__ = ["check_path", "screen", "Screened"]

#: samples of the path per grid interval for the joint-limit check
PATH_SAMPLES = 8
#: samples of the path for its regularity check (the minima of |q'| between them are
#: located; independent of the grid, so a plan and its half-grid estimate agree)
REGULARITY_SAMPLES = 2048
#: golden-section steps on a bracket of two sample spacings: 0.618^60 ~ 3e-13 of it
REGULARITY_STEPS = 60
#: |q'(s)| below VANISH of its largest value: q' vanishes there (round-off of a path
#: built to stop, e.g. the turn of an out-and-back spline: ~1e-12 at its turn)
VANISH = 1e-6
#: |q'(s)| below CUSP of its largest value with the direction of motion reversed across
#: that point: a cusp, numerically (a path counts as regular from 1e-3 on, which the tests
#: hold to; the near-cusps of the randomized benchmark were at 6e-6 to 7e-5,
#: docs/bench/robustness.md)
CUSP = 1e-4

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
    ``joint_limits``) or is singular (q'(s) vanishes, see :func:`_check_regular`)."""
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
    _check_regular(path)


def _speed(path: Path, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(path(np.clip(s, 0.0, 1.0), 1), dtype=float)
    return d, np.linalg.norm(d, axis=1)


def _check_regular(path: Path) -> None:
    """A path is singular only where |q'(s)| vanishes: below VANISH of its largest value,
    or below CUSP while the direction of motion reverses across that point (a cusp, an
    out-and-back).  The minima of |q'| are located between the REGULARITY_SAMPLES samples
    (a golden-section search on the bracket of every sampled local minimum and of every
    sample pair whose tangents point apart), so a tight but regular turn, whose tangent
    rotates by more than 90 degrees between two samples, is not one; the samples do not
    depend on the grid, so every grid of one path gets the same verdict."""
    s = np.linspace(0.0, 1.0, REGULARITY_SAMPLES + 1)
    d, norm = _speed(path, s)
    scale = float(norm.max())
    if not np.isfinite(scale):
        raise PathError("path", "q'(s) is not finite", value=scale)
    if scale == 0.0:
        raise PathError("path", "the path does not move (q'(s) = 0 everywhere)")
    inner = np.arange(1, s.size - 1)
    # sampled local minima; a run of equal samples (|q'| constant, e.g. a straight line in
    # joint space) is none: nothing dips between samples that tie exactly
    left, right = norm[inner - 1], norm[inner + 1]
    here = norm[inner]
    local = inner[(here <= left) & (here <= right) & ((here < left) | (here < right))]
    apart = np.flatnonzero(np.einsum("ij,ij->i", d[:-1], d[1:]) < 0)
    centre = np.unique(np.concatenate([local, apart, apart + 1, [0, s.size - 1]]))
    h = s[1] - s[0]
    lo, hi = np.maximum(s[centre] - h, 0.0), np.minimum(s[centre] + h, 1.0)
    # golden-section search for the minimum of |q'|^2 on each bracket, all at once
    g = (np.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = _speed(path, x1)[1], _speed(path, x2)[1]
    for _ in range(REGULARITY_STEPS):
        left = f1 <= f2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2n = np.where(left, x1, lo + g * (hi - lo))
        x1n = np.where(left, hi - g * (hi - lo), x2)
        fn = _speed(path, np.where(left, x1n, x2n))[1]
        f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
        x1, x2 = x1n, x2n
    sm = np.where(f1 <= f2, x1, x2)
    # the bracket's ends and samples count too (a minimum at s = 0 or 1, say)
    cand_s = np.concatenate([sm, s[centre]])
    cand_f = np.concatenate([np.minimum(f1, f2), norm[centre]])
    # the direction on either side of each minimum: reversed if they point apart
    w = 2.0 * h
    da, db = _speed(path, cand_s - w)[0], _speed(path, cand_s + w)[0]
    reverses = np.einsum("ij,ij->i", da, db) < 0
    bad = (cand_f < VANISH * scale) | ((cand_f < CUSP * scale) & reverses)
    if bad.any():
        k = int(np.argmin(np.where(bad, cand_s, np.inf)))      # the first along the path
        raise PathError("path", f"the path is singular near s = {cand_s[k]:.4g}: q'(s) "
                        f"vanishes there (|q'| = {cand_f[k]:.3g}, max {scale:.3g})"
                        + (" and the direction of motion reverses" if reverses[k] else "")
                        + "; split it into two paths at that point",
                        value=float(cand_s[k]))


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
        if not isinstance(c.form, LinearForm):
            continue            # a nonlinear spring's row: the solver decides it
        C, lo, hi = c.scaled()
        other = np.any(C[:, :, _OTHER] != 0, axis=(0, 2))       # (n,) at any point
        sqrt_b = c.form.sqrt_b
        for j in range(C.shape[1]):
            if sqrt_b:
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
    assert isinstance(c.form, LinearForm)
    return Screened(c, j, first, last, float(c.form.coeffs[e, j, 0]))
