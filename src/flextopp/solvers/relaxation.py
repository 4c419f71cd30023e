"""Stage 6c: the convex (linear) relaxation of the lifted program, bound tightening, and the
certified lower bound on T.

On boxes for (b, a1, a2, a3) at every evaluation point, each product of
:mod:`flextopp.solvers.lifted` is replaced by its McCormick envelope (bilinear terms) or by tangents
and a secant (squares, sigma = sqrt(b)); the convex objective sum_g w_g / sqrt(b_g) is replaced
by tangent cuts, refined at the LP solution until the bound stops moving (Kelley).  Every cut
is a valid under-estimator, so the LP optimum is a lower bound on T for *every* point of the
transcribed problem, whatever the LP's iterate: a certificate that needs no branching.

Boxes: :func:`linear_boxes` runs optimisation-based bound tightening (OBBT): it minimises
and maximises each state at each evaluation point over the rows that are linear in the
states (link velocity as b q'^2 <= v^2, link acceleration, motor angle, deflection, elastic
torque) and the objective cut-off T <= T_incumbent.  (Further OBBT rounds over the McCormick
relaxation itself were measured and dropped: on qb-2dof ED at N = 12 three more rounds took
50 s each and moved the relaxation's gap only from 54 % to 45 %; see docs/method.md §8.)

LPs are solved with HiGHS through ``highspy``, whose simplex re-solves warm after a change of
objective: OBBT needs thousands of LPs on one matrix.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..core.monomials import INDEX, LINEAR, MONOMIALS, PRODUCTS
from ..errors import import_extra
from .lifted import LiftedProgram, LiftedRow

__all__ = ["Boxes", "Relaxation", "linear_boxes", "lower_bound", "B_FLOOR"]

#: floor on b at evaluation and Gauss points, as in the local NLP (solver.B_MIN)
B_FLOOR = 1e-8
#: products whose box exceeds this in magnitude get no envelope (rows are scaled to bound
#: half-width 1, so such a term is ~1e6 times any bound: its envelope carries no information
#: and only spoils the LP's conditioning)
PRODUCT_CAP = 1e6
_INF = np.inf


@dataclass
class Boxes:
    """lo/hi of (b, a1, a2, a3) at every evaluation point: arrays of shape (4, E)."""

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def unbounded(cls, E: int) -> "Boxes":
        lo = np.full((4, E), -_INF)
        lo[0] = B_FLOOR
        return cls(lo, np.full((4, E), _INF))

    def contains(self, states: np.ndarray, tol: float = 1e-7) -> bool:
        scale = 1.0 + np.abs(states)
        return bool(np.all(states >= self.lo - tol * scale) and
                    np.all(states <= self.hi + tol * scale))


def _product_box(lo: np.ndarray, hi: np.ndarray, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Interval of x_i * x_j (NaN-free: inf * 0 counts as 0 ... but only finite boxes are
    used for envelopes)."""
    if i == j:
        a, b = lo[i], hi[i]
        top = np.maximum(a * a, b * b)
        bot = np.where((a <= 0) & (b >= 0), 0.0, np.minimum(a * a, b * b))
        return bot, top
    with np.errstate(invalid="ignore"):
        c = np.stack([lo[i] * lo[j], lo[i] * hi[j], hi[i] * lo[j], hi[i] * hi[j]])
    c = np.nan_to_num(c, nan=0.0)
    return c.min(axis=0), c.max(axis=0)


@contextlib.contextmanager
def _quiet():
    """HiGHS prints a banner on construction; keep it out of the user's terminal."""
    fd = os.dup(1)
    try:
        with open(os.devnull, "w") as dn:
            os.dup2(dn.fileno(), 1)
            yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)


class _Builder:
    """Accumulates sparse rows lo <= A x <= hi over a growing set of columns."""

    def __init__(self, n0: int) -> None:
        self.n = n0
        self.col_lo: list[np.ndarray] = [np.full(n0, -_INF)]
        self.col_hi: list[np.ndarray] = [np.full(n0, _INF)]
        self.blocks: list[sp.csr_matrix] = []
        self.lo: list[np.ndarray] = []
        self.hi: list[np.ndarray] = []

    def cols(self, k: int, lo: np.ndarray | float = -_INF, hi: np.ndarray | float = _INF) -> int:
        start = self.n
        self.n += k
        self.col_lo.append(np.broadcast_to(np.asarray(lo, float), (k,)).copy())
        self.col_hi.append(np.broadcast_to(np.asarray(hi, float), (k,)).copy())
        return start

    def rows(self, A: sp.spmatrix, lo: np.ndarray | float, hi: np.ndarray | float) -> None:
        A = sp.csr_matrix(A)
        self.blocks.append(A)
        m = A.shape[0]
        self.lo.append(np.broadcast_to(np.asarray(lo, float), (m,)).copy())
        self.hi.append(np.broadcast_to(np.asarray(hi, float), (m,)).copy())

    def col(self, start: int, k: int) -> sp.csr_matrix:
        """Selector rows (k x n) of columns start..start+k-1 (padded later)."""
        return sp.csr_matrix((np.ones(k), (np.arange(k), start + np.arange(k))),
                             shape=(k, start + k))

    def matrix(self) -> sp.csr_matrix:
        mats = []
        for B in self.blocks:
            B = sp.csr_matrix(B)
            if B.shape[1] < self.n:
                B = sp.hstack([B, sp.csr_matrix((B.shape[0], self.n - B.shape[1]))]).tocsr()
            mats.append(B)
        return sp.vstack(mats).tocsr()


def _pad(A: sp.spmatrix, n: int) -> sp.csr_matrix:
    A = sp.csr_matrix(A)
    if A.shape[1] < n:
        A = sp.hstack([A, sp.csr_matrix((A.shape[0], n - A.shape[1]))]).tocsr()
    return A


def _mccormick(bld: "_Builder", W: sp.spmatrix, X: sp.spmatrix, Y: sp.spmatrix,
               xl: np.ndarray, xu: np.ndarray, yl: np.ndarray, yu: np.ndarray) -> None:
    """McCormick envelope of w = x y (rows W, X, Y give w, x, y; boxes [xl, xu] x [yl, yu]):
    w >= yl x + xl y - xl yl, w >= yu x + xu y - xu yu,
    w <= yl x + xu y - xu yl, w <= yu x + xl y - xl yu."""
    D = sp.diags
    for cx, cy, k0, lower in ((yl, xl, xl * yl, True), (yu, xu, xu * yu, True),
                              (yl, xu, xu * yl, False), (yu, xl, xl * yu, False)):
        A = _pad(W, bld.n) - _pad(D(cx) @ X, bld.n) - _pad(D(cy) @ Y, bld.n)
        if lower:
            bld.rows(A, -k0, _INF)
        else:
            bld.rows(A, -_INF, -k0)


def _highs(A: sp.spmatrix, row_lo: np.ndarray, row_hi: np.ndarray, col_lo: np.ndarray,
           col_hi: np.ndarray, cost: np.ndarray):
    """A HiGHS instance holding lo <= A x <= hi, with every row scaled to unit largest
    coefficient (the state rows carry 1/h^3; unscaled, HiGHS's tolerances let a bound on the
    convex R problem come out 3.8e-6 above its optimum).  Empty rows that hold anyway are
    left out."""
    highspy = import_extra("highspy", "lower bounds and global mode", "global")

    A = sp.csr_matrix(A)
    scale = np.asarray(abs(A).max(axis=1).todense()).ravel()
    keep = (scale > 0) | (row_lo > 0) | (row_hi < 0)
    scale = np.where(scale > 0, scale, 1.0)[keep]
    A = sp.csr_matrix(sp.diags(1.0 / scale) @ A[keep])
    with _quiet():
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = A.shape[1], A.shape[0]
    lp.col_cost_ = np.asarray(cost, float)
    lp.col_lower_ = np.asarray(col_lo, float)
    lp.col_upper_ = np.asarray(col_hi, float)
    lp.row_lower_ = row_lo[keep] / scale
    lp.row_upper_ = row_hi[keep] / scale
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.start_ = A.indptr.astype(np.int32)
    lp.a_matrix_.index_ = A.indices.astype(np.int32)
    lp.a_matrix_.value_ = A.data
    h.passModel(lp)
    return h


def _product_envelopes(bld: _Builder, prog: LiftedProgram, boxes: Boxes) -> dict[str, int]:
    """A column per product monomial and point with its envelope on the boxes (tangents and
    secant for squares, McCormick for bilinear products); returns each product's first
    column."""
    E, M, lo, hi = prog.E, prog.maps, boxes.lo, boxes.hi
    fin = np.isfinite(lo) & np.isfinite(hi)
    pcol: dict[str, int] = {}
    for name in prog.products:
        i, j = PRODUCTS[name]
        plo, phi = _product_box(lo, hi, i, j)
        # an envelope on a box of size beyond PRODUCT_CAP only ruins the LP's numerics:
        # such a product stays free (always a valid relaxation)
        ok = fin[i] & fin[j] & (np.maximum(np.abs(plo), np.abs(phi)) <= PRODUCT_CAP)
        start = bld.cols(E, np.where(ok, plo, -_INF), np.where(ok, phi, _INF))
        pcol[name] = start
        W = bld.col(start, E)
        e = np.flatnonzero(ok)
        if e.size == 0:
            continue
        Xi, Xj, We = M[i][e], M[j][e], W[e]
        xl, xu, yl, yu = lo[i, e], hi[i, e], lo[j, e], hi[j, e]
        D = sp.diags
        if i == j:
            # w >= tangents at xl, xu, mid: w - 2 x0 x >= -x0^2; w <= (xl+xu) x - xl xu
            for x0 in (xl, xu, 0.5 * (xl + xu)):
                bld.rows(_pad(We, bld.n) - _pad(D(2 * x0) @ Xi, bld.n), -x0 * x0, _INF)
            bld.rows(_pad(We, bld.n) - _pad(D(xl + xu) @ Xi, bld.n), -_INF, -xl * xu)
        else:
            _mccormick(bld, We, Xi, Xj, xl, xu, yl, yu)
    return pcol


def _sqrt_envelope(bld: _Builder, prog: LiftedProgram, boxes: Boxes
                   ) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """Columns sigma = sqrt(b) per point: secant below, tangents above.  Returns their
    selection matrix and the box of sigma."""
    E, M, lo, hi = prog.E, prog.maps, boxes.lo, boxes.hi
    bl, bu = lo[0], hi[0]
    sl, su = np.sqrt(bl), np.where(np.isfinite(bu), np.sqrt(bu), _INF)
    s0 = bld.cols(E, sl, su)
    S = bld.col(s0, E)
    e = np.flatnonzero(np.isfinite(bu) & (bu > bl))
    if e.size:
        slope = (su[e] - sl[e]) / (bu[e] - bl[e])
        bld.rows(_pad(S[e], bld.n) - _pad(sp.diags(slope) @ M[0][e], bld.n),
                 sl[e] - slope * bl[e], _INF)
    for frac in (0.0, 0.25, 0.5, 1.0):
        b0 = np.where(np.isfinite(bu), bl + frac * (np.where(np.isfinite(bu), bu, bl) - bl), bl)
        b0 = np.maximum(b0, B_FLOOR)
        # sigma <= sqrt(b0) + (b - b0) / (2 sqrt(b0))
        bld.rows(_pad(S, bld.n) - _pad(sp.diags(0.5 / np.sqrt(b0)) @ M[0], bld.n),
                 -_INF, np.sqrt(b0) - 0.5 * b0 / np.sqrt(b0))
    return S, sl, su


def _velocity_row(bld: _Builder, prog: LiftedProgram, boxes: Boxes, row: LiftedRow, jnt: int,
                  c: np.ndarray, S: sp.csr_matrix, sl: np.ndarray, su: np.ndarray) -> None:
    """A velocity-level row sqrt(b) L(b, a1, a2): sigma c0 directly (and squared, linear in
    b) when L is constant, else v = sigma * l with l = L and McCormick on their boxes."""
    E, M, lo, hi = prog.E, prog.maps, boxes.lo, boxes.hi
    used = np.flatnonzero(np.any(c != 0, axis=0))
    if set(used) <= {0}:
        bld.rows(_pad(sp.diags(c[:, 0]) @ S, bld.n), row.lower[:, jnt],
                 row.upper[:, jnt])
        # the same bound squared, linear in b: c0^2 b <= max(lo^2, hi^2)
        top = np.maximum(row.lower[:, jnt] ** 2, row.upper[:, jnt] ** 2)
        bld.rows(_pad(sp.diags(c[:, 0] ** 2) @ M[0], bld.n), -_INF, top)
        return
    # v = sigma * l, l = L(b, a1, a2) affine
    L = sum(sp.diags(c[:, INDEX[nm]]) @ M[LINEAR[nm]]
            for nm in ("b", "a1", "a2"))
    llo = c[:, 0].copy(); lhi = c[:, 0].copy()
    for nm in ("b", "a1", "a2"):
        k = INDEX[nm]
        with np.errstate(invalid="ignore", over="ignore"):
            t = np.stack([c[:, k] * lo[LINEAR[nm]], c[:, k] * hi[LINEAR[nm]]])
            t = np.where(c[:, k] == 0, 0.0, t)
            llo = llo + t.min(axis=0); lhi = lhi + t.max(axis=0)
    vlo, vhi = _product_box(np.stack([sl, llo]), np.stack([su, lhi]), 0, 1)
    ok = (np.isfinite(llo) & np.isfinite(lhi) & np.isfinite(su) &
          (np.maximum(np.abs(vlo), np.abs(vhi)) <= PRODUCT_CAP))
    llo = np.where(ok, llo, -_INF)
    lhi = np.where(ok, lhi, _INF)
    l0 = bld.cols(E, llo, lhi)
    Lc = bld.col(l0, E)
    bld.rows(_pad(Lc, bld.n) - _pad(L, bld.n), c[:, 0], c[:, 0])
    v0 = bld.cols(E, np.where(ok, vlo, -_INF), np.where(ok, vhi, _INF))
    V = bld.col(v0, E)
    bld.rows(_pad(V, bld.n), row.lower[:, jnt], row.upper[:, jnt])
    e = np.flatnonzero(ok)
    if e.size:
        _mccormick(bld, V[e], S[e], Lc[e], sl[e], su[e], llo[e], lhi[e])


def _plain_row(bld: _Builder, prog: LiftedProgram, row: LiftedRow, jnt: int, c: np.ndarray,
               pcol: dict[str, int]) -> None:
    """An acceleration-level row: linear in the states and the product columns."""
    E, nz, M = prog.E, prog.n_vars, prog.maps
    used = np.flatnonzero(np.any(c != 0, axis=0))
    A = sp.csr_matrix((E, nz))
    for k in used.tolist():
        nm = MONOMIALS[k]
        if nm == "1":
            continue
        if nm in PRODUCTS:
            A = _pad(A, bld.n) + _pad(sp.diags(c[:, k]) @ bld.col(pcol[nm], E),
                                      bld.n)
        else:
            A = _pad(A, bld.n) + _pad(sp.diags(c[:, k]) @ M[LINEAR[nm]], bld.n)
    bld.rows(A, row.lower[:, jnt] - c[:, 0], row.upper[:, jnt] - c[:, 0])


@dataclass
class Relaxation:
    """The LP relaxation of a lifted program on given boxes, in HiGHS."""

    prog: LiftedProgram
    boxes: Boxes
    cutoff: float | None
    highs: Any
    n_cols: int
    r_start: int
    b_gauss: sp.csr_matrix
    status: str = ""

    @classmethod
    def build(cls, prog: LiftedProgram, boxes: Boxes, cutoff: float | None = None,
              tangents: np.ndarray | None = None) -> "Relaxation":
        """The LP: state boxes and the floor on b, one envelope builder per kind
        (products, sqrt(b), velocity-level rows, plain rows), the objective's tangent cuts
        and the cut-off T <= ``cutoff``."""
        lo, hi = boxes.lo, boxes.hi
        bld = _Builder(prog.n_vars)
        M = prog.maps
        for d in range(4):
            bld.rows(M[d], np.where(np.abs(lo[d]) <= PRODUCT_CAP ** 1.5, lo[d], -_INF),
                     np.where(np.abs(hi[d]) <= PRODUCT_CAP ** 1.5, hi[d], _INF))
        G = prog.gauss_map.shape[0]
        bld.rows(prog.gauss_map, B_FLOOR, _INF)
        pcol = _product_envelopes(bld, prog, boxes)
        S, sl, su = _sqrt_envelope(bld, prog, boxes)
        for row in prog.rows:
            for jnt in range(row.coeffs.shape[1]):
                c = row.coeffs[:, jnt, :]
                if row.sqrt_b:
                    _velocity_row(bld, prog, boxes, row, jnt, c, S, sl, su)
                else:
                    _plain_row(bld, prog, row, jnt, c, pcol)
        # objective: r_g >= 1/sqrt(b_g), tangent cuts
        r0 = bld.cols(G, 0.0, _INF)
        R = bld.col(r0, G)
        if tangents is None:
            bmax = np.nanmax(np.where(np.isfinite(hi[0]), hi[0], np.nan)) \
                if np.any(np.isfinite(hi[0])) else 1e3
            tangents = np.geomspace(max(np.min(lo[0]), 1e-4), max(bmax, 1e-3), 12)
        rel = cls(prog=prog, boxes=boxes, cutoff=cutoff, highs=None, n_cols=0, r_start=r0,
                  b_gauss=prog.gauss_map)
        for b0 in np.atleast_1d(tangents):
            bld.rows(*rel._tangent_rows(R, np.full(G, float(b0)), bld.n))
        w = prog.gauss_weights
        if cutoff is not None:
            bld.rows(_pad(sp.csr_matrix(np.concatenate([np.zeros(r0), w])[None, :]), bld.n),
                     -_INF, cutoff)
        n = bld.n
        cost = np.zeros(n)
        cost[r0:r0 + G] = w
        h = _highs(bld.matrix(), np.concatenate(bld.lo), np.concatenate(bld.hi),
                   np.concatenate(bld.col_lo), np.concatenate(bld.col_hi), cost)
        rel.highs, rel.n_cols = h, n
        return rel

    def _tangent_rows(self, R: sp.spmatrix, b0: np.ndarray, n: int):
        # r >= 1.5 b0^-1/2 - 0.5 b0^-3/2 b  <=>  r + 0.5 b0^-3/2 b >= 1.5 b0^-1/2
        A = _pad(R, n) + _pad(sp.diags(0.5 * b0 ** -1.5) @ self.b_gauss, n)
        return A, 1.5 / np.sqrt(b0), _INF

    # -- solving -------------------------------------------------------------------------
    def _run(self) -> bool:
        highspy = import_extra("highspy", "lower bounds and global mode", "global")
        self.highs.run()
        st = self.highs.getModelStatus()
        self.status = str(st)
        return st == highspy.HighsModelStatus.kOptimal

    def solve_bound(self, max_rounds: int = 30, rtol: float = 1e-7) -> tuple[float, np.ndarray | None]:
        """Minimise T over the relaxation, adding tangent cuts at the LP's b_g until the LP
        value and the true sum_g w_g / sqrt(b_g) of its iterate agree to ``rtol`` (or the
        LP stops moving).  Returns (lower bound, z of the last LP solution); the bound is
        -inf/+inf if the LP is unbounded/infeasible."""
        highspy = import_extra("highspy", "lower bounds and global mode", "global")
        prog, G = self.prog, self.prog.gauss_map.shape[0]
        w = prog.gauss_weights
        h = self.highs
        cost = np.zeros(self.n_cols)
        cost[self.r_start:self.r_start + G] = w
        h.changeColsCost(self.n_cols, np.arange(self.n_cols, dtype=np.int32), cost)
        h.changeObjectiveSense(highspy.ObjSense.kMinimize)
        last = -_INF
        x = None
        for _ in range(max_rounds):
            if not self._run():
                # simplex trouble on a badly conditioned LP: try the interior point method
                h.setOptionValue("solver", "ipm")
                ok = self._run()
                h.setOptionValue("solver", "simplex")
                if not ok:
                    st = h.getModelStatus()
                    if st == highspy.HighsModelStatus.kInfeasible:
                        return _INF, None
                    # every earlier round's value is a valid bound
                    return float(last), x[: prog.n_vars] if x is not None else None
            val = h.getInfo().objective_function_value
            x = np.asarray(h.getSolution().col_value)
            bg = np.maximum(prog.gauss_map @ x[: prog.n_vars], B_FLOOR)
            true = float(np.sum(w / np.sqrt(bg)))
            if true - val <= rtol * abs(val) or val - last <= rtol * abs(val):
                return float(val), x[: prog.n_vars]
            last = val
            R = sp.csr_matrix((np.ones(G), (np.arange(G), self.r_start + np.arange(G))),
                              shape=(G, self.n_cols))
            A, lo, hi = self._tangent_rows(R, bg, self.n_cols)
            A = sp.csr_matrix(A)
            h.addRows(A.shape[0], lo, np.full(A.shape[0], h.getInfinity()), A.nnz,
                      A.indptr[:-1].astype(np.int32), A.indices.astype(np.int32), A.data)
        return float(last), x[: prog.n_vars] if x is not None else None


def _linear_rows(prog: LiftedProgram) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """Rows of the program that are linear in c: every row using only {1, b, a1}, and every
    velocity-level row sqrt(b) * C0 written as C0^2 b <= max(lower^2, upper^2)."""
    M = prog.maps
    A, lo, hi = [], [], []
    for row in prog.rows:
        C = row.coeffs
        for j in range(C.shape[1]):
            c = C[:, j, :]
            used = set(np.flatnonzero(np.any(c != 0, axis=0)))
            if row.sqrt_b:
                if used <= {0}:
                    A.append(sp.diags(c[:, 0] ** 2) @ M[0])
                    lo.append(np.full(prog.E, -_INF))
                    hi.append(np.maximum(row.lower[:, j] ** 2, row.upper[:, j] ** 2))
            elif used <= {0, 1, 2}:
                A.append(sp.diags(c[:, 1]) @ M[0] + sp.diags(c[:, 2]) @ M[1])
                lo.append(row.lower[:, j] - c[:, 0]); hi.append(row.upper[:, j] - c[:, 0])
    A.append(M[0]); lo.append(np.full(prog.E, B_FLOOR)); hi.append(np.full(prog.E, _INF))
    A.append(prog.gauss_map); lo.append(np.full(prog.gauss_map.shape[0], B_FLOOR))
    hi.append(np.full(prog.gauss_map.shape[0], _INF))
    return sp.vstack(A).tocsr(), np.concatenate(lo), np.concatenate(hi)


def _cutoff_rows(prog: LiftedProgram, cutoff: float, c_inc: np.ndarray | None
                 ) -> tuple[sp.csr_matrix, np.ndarray]:
    """T(c) = sum_g w_g b_g^-1/2 is convex, so T(c0) + grad T(c0) (c - c0) <= T(c) <= cutoff
    for every profile c0: tangent planes at the incumbent and at scaled copies of it."""
    w, Gm = prog.gauss_weights, prog.gauss_map
    profiles = []
    if c_inc is not None:
        profiles += [f * c_inc for f in (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 4.0)]
    rows, rhs = [], []
    for c0 in profiles:
        b0 = Gm @ c0
        if np.any(b0 <= 0):
            continue
        # sum w (1.5 b0^-1/2 - 0.5 b0^-3/2 b) <= cutoff
        g = -0.5 * (w * b0 ** -1.5) @ Gm
        rows.append(np.asarray(g).ravel()); rhs.append(cutoff - 1.5 * np.sum(w / np.sqrt(b0)))
    if not rows:
        return sp.csr_matrix((0, prog.n_vars)), np.zeros(0)
    return sp.csr_matrix(np.vstack(rows)), np.array(rhs)


def linear_boxes(prog: LiftedProgram, cutoff: float | None = None,
                 c_inc: np.ndarray | None = None, margin: float = 1e-7,
                 b_box: tuple[np.ndarray, np.ndarray] | None = None) -> Boxes:
    """Boxes of (b, a1, a2, a3) at every evaluation point: min and max of each over the
    rows linear in c (:func:`_linear_rows`) and the objective cut-off T <= ``cutoff``
    (tangent planes, :func:`_cutoff_rows`).  An LP in the N + 4 spline coefficients per
    bound; HiGHS re-solves warm from the previous basis.  ``b_box``: (lower, upper) of b
    at every evaluation point, imposed too (a node of a branching on b: the boxes of the
    other states tightened given b's)."""
    highspy = import_extra("highspy", "lower bounds and global mode", "global")

    A, lo, hi = _linear_rows(prog)
    if b_box is not None:
        A = sp.vstack([A, prog.maps[0]]).tocsr()
        lo = np.concatenate([lo, np.asarray(b_box[0], float)])
        hi = np.concatenate([hi, np.asarray(b_box[1], float)])
    if cutoff is not None:
        Ac, rc = _cutoff_rows(prog, cutoff, c_inc)
        A = sp.vstack([A, Ac]).tocsr()
        lo = np.concatenate([lo, np.full(rc.size, -_INF)]); hi = np.concatenate([hi, rc])
    n = prog.n_vars
    h = _highs(A, lo, hi, np.full(n, -_INF), np.full(n, _INF), np.zeros(n))
    idx = np.arange(n, dtype=np.int32)
    bx = Boxes.unbounded(prog.E)
    OK, UNB = highspy.HighsModelStatus.kOptimal, highspy.HighsModelStatus.kUnbounded
    for d in range(4):
        Md = prog.maps[d].toarray()
        for e in range(prog.E):
            scale = float(np.max(np.abs(Md[e])))
            if scale == 0.0:
                continue
            for sgn, arr in ((1.0, bx.lo), (-1.0, bx.hi)):
                # objective scaled to unit size: the rows of a3 carry 1/h^3
                h.changeColsCost(n, idx, sgn * Md[e] / scale)
                h.run()
                st = h.getModelStatus()
                if st not in (OK, UNB):
                    # a warm start can fail after an unbounded LP: solve afresh
                    h.clearSolver()
                    h.run()
                    st = h.getModelStatus()
                if st == OK:
                    v = sgn * scale * h.getInfo().objective_function_value
                    # the LP optimum is exact to HiGHS's tolerances: widen by ``margin``
                    arr[d, e] = v - sgn * margin * (1.0 + abs(v))
                # otherwise (unbounded, or an LP HiGHS cannot solve) the box stays open,
                # which is always valid
        bx.lo[0] = np.maximum(bx.lo[0], B_FLOOR)
    return bx


def lower_bound(prog: LiftedProgram, boxes: Boxes) -> tuple[float, np.ndarray | None]:
    """The relaxation's lower bound on T on ``boxes`` (no cut-off).  If HiGHS cannot solve
    the LP with the envelopes (seen on panda-sea at N = 150: status unknown with simplex
    and with the interior point method), the bound of the rows linear in the states alone
    is returned: weaker, still valid."""
    val, c = Relaxation.build(prog, boxes, None).solve_bound()
    if np.isfinite(val) or val > 0:
        return val, c
    return Relaxation.build(prog, Boxes.unbounded(prog.E), None).solve_bound()
