"""b(u) on a grid: the C^3 piecewise quartic and its linear maps.

The decision function b(u) = (du/dt)^2 on the end-clustered path (see
:class:`flextopp.path.EndClusteredPath`) is a C^3 piecewise quartic: node states
(b, a1, a2, a3)_j, j = 0..N, with a1 = b', a2 = b'', a3 = b''', and a constant fourth
derivative w_j on each interval.  Continuity of the four node states is a set of *linear*
equalities, so every (b, a1, a2, a3) anywhere on the grid is a linear map of the decision
vector z = (b, a1, a2, a3 at the nodes, w on the intervals).

Why a C^3 quartic: a3 = b''' is continuous, so motor torque and snap (which contain a3 b) are
continuous in s and a bound imposed at the nodes and interval midpoints holds in between up
to O(h^2); the paper's piecewise cubic Lagrange b has a3 jumping at every node.  With the
end-clustered path b stays positive and smooth at both ends, so T = int du / sqrt(b) is a
smooth integral and a 4-point Gauss rule per interval integrates it to ~1e-9 relative.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

__all__ = ["Grid", "PiecewiseQuartic", "state_maps", "continuity_matrix", "quartic_basis",
           "design_matrix", "spline_maps", "spline_bands", "fit_spline", "GAUSS_POINTS"]

GAUSS_POINTS = 4
_FACT = np.array([1.0, 1.0, 2.0, 6.0, 24.0])



@functools.lru_cache(maxsize=8)
def _leggauss(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1] (computed once per rule: NumPy's
    eigenvalue solve costs ~0.3 ms a call, read-only arrays)."""
    x, w = np.polynomial.legendre.leggauss(points)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w

@dataclass(frozen=True)
class Grid:
    """Nodes u_0 = 0 < ... < u_N = 1 of the (re-timed) path coordinate."""

    u: np.ndarray

    @classmethod
    def uniform(cls, N: int) -> "Grid":
        return cls(np.linspace(0.0, 1.0, int(N) + 1))

    @property
    def N(self) -> int:
        return int(self.u.size - 1)

    @property
    def h(self) -> np.ndarray:
        return np.diff(self.u)

    @property
    def n_z(self) -> int:
        return 4 * (self.N + 1) + self.N

    def locate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interval index and local offset tau = u - u_j of each point."""
        j = np.clip(np.searchsorted(self.u, u, side="right") - 1, 0, self.N - 1)
        return j, u - self.u[j]

    def midpoints(self) -> np.ndarray:
        return 0.5 * (self.u[:-1] + self.u[1:])

    def gauss(self, points: int = GAUSS_POINTS) -> tuple[np.ndarray, np.ndarray]:
        """Gauss-Legendre points and weights on every interval (flattened)."""
        x, w = _leggauss(points)
        h = self.h[:, None]
        u = self.u[:-1, None] + h * (x[None, :] + 1) / 2
        return u.ravel(), (h * w[None, :] / 2).ravel()


def state_maps(grid: Grid, u: np.ndarray) -> list[sp.csr_matrix]:
    """Sparse matrices E_d (len(u) x n_z) with (b, a1, a2, a3)(u) = E_d @ z, d = 0..3.

    Layout of z: b_0..b_N, a1_0..a1_N, a2_0..a2_N, a3_0..a3_N, w_0..w_{N-1}.
    """
    N = grid.N
    j, tau = grid.locate(np.asarray(u, dtype=float))
    rows = np.arange(j.size)
    mats = []
    for d in range(4):
        r, c, v = [], [], []
        for k in range(d, 4):                 # node state of order k contributes tau^(k-d)
            r.append(rows); c.append(k * (N + 1) + j); v.append(tau ** (k - d) / _FACT[k - d])
        r.append(rows); c.append(4 * (N + 1) + j); v.append(tau ** (4 - d) / _FACT[4 - d])
        mats.append(sp.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))),
                                  shape=(j.size, grid.n_z)))
    return mats


def continuity_matrix(grid: Grid) -> sp.csr_matrix:
    """A with A z = 0 iff the node states are the end values of the previous interval."""
    N = grid.N
    h = grid.h
    blocks = []
    idx = np.arange(N)
    for d in range(4):
        r, c, v = [idx], [d * (N + 1) + idx + 1], [-np.ones(N)]
        for k in range(d, 4):
            r.append(idx); c.append(k * (N + 1) + idx); v.append(h ** (k - d) / _FACT[k - d])
        r.append(idx); c.append(4 * (N + 1) + idx); v.append(h ** (4 - d) / _FACT[4 - d])
        blocks.append(sp.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))),
                                    shape=(N, grid.n_z)))
    return sp.vstack(blocks).tocsr()


def design_matrix(x: np.ndarray, t: np.ndarray, k: int) -> sp.csr_matrix:
    """(len(x), len(t) - k - 1) values of the degree-k B-splines on the knots t at the
    points x in [t[k], t[-k-1]] (a point on the last knot in the last non-empty interval):
    in each interval the k + 1 non-zero ones by de Boor's recurrence, all points at once; SciPy's ``BSpline.design_matrix`` without
    importing ``scipy.interpolate``."""
    first, h = _design_band(np.asarray(x, dtype=float), np.asarray(t, dtype=float), k)
    m, n = h.shape[0], np.asarray(t).size - k - 1
    cols = first[:, None] + np.arange(k + 1)[None, :]
    rows = np.repeat(np.arange(m), k + 1)
    return sp.csr_matrix((h.ravel(), (rows, cols.ravel())), shape=(m, n))


def _design_band(x: np.ndarray, t: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(first, h): the k + 1 non-zero degree-k B-splines at each point x, h[:, q] the one of
    index first + q (:func:`design_matrix`'s values, as a band): for each point its span
    t[i] <= x < t[i + 1], k <= i <= n - 1 (empty intervals skipped: at most the last
    non-empty one), then de Boor's recurrence in the order of SciPy's evaluate_all_bspl
    (so its values are the same to the last bit), compiled
    (:func:`flextopp.transcription._spline_kernels.design_band`)."""
    from ._spline_kernels import design_band
    return design_band(np.ascontiguousarray(x, dtype=float),
                       np.ascontiguousarray(t, dtype=float), int(k))


def spline_bands(u: np.ndarray, x: np.ndarray, dmax: int) -> tuple[np.ndarray, np.ndarray]:
    """(first, bands): the d-th derivative (d = 0..dmax) at x of the quartic B-spline with
    coefficients c on the knots u (5-fold at the ends) is
    sum_p bands[d, :, p] c[first + p], p = 0..4: :func:`spline_maps` as dense bands.
    Derivatives by the exact recurrence on the coefficients (a degree-(4 - d) spline on the
    inner knots, D_d = diag-difference products, here), the sums per point in the order of
    the sparse products it replaces (the same numbers to the last bit, at a fraction of the
    cost; compiled: :func:`flextopp.transcription._spline_kernels.derivative_bands`)."""
    from ._spline_kernels import derivative_bands
    k = 4
    x = np.ascontiguousarray(x, dtype=float)
    t = np.concatenate([[u[0]] * k, u, [u[-1]] * k]).astype(float)
    n = t.size - k - 1
    # D_d[r, o]: coefficient of c[r + o] in the d-th derivative spline's coefficient r,
    # side by side in Ds[d, :n - d, :d + 1]
    Ds = np.zeros((dmax + 1, n, dmax + 1))
    D = np.ones((n, 1))
    tt, kk = t, k
    Ds[0, :, :1] = D
    for d in range(1, dmax + 1):
        mm = tt.size - kk - 1
        f = kk / (tt[kk + 1: kk + mm] - tt[1: mm])
        new = np.zeros((mm - 1, d + 1))
        # row r of diags([-f, f], [0, 1]) @ D: (-f_r) D[r] then + f_r D[r + 1]
        new[:, :d] = -f[:, None] * D[:-1, :]
        new[:, 1:] += f[:, None] * D[1:, :]    # (0 + x = x where only this term is)
        D = new
        tt, kk = tt[1:-1], kk - 1
        Ds[d, :D.shape[0], :d + 1] = D
    first, out, same = derivative_bands(x, t, k, Ds, int(dmax))
    assert same, "B-spline spans differ between levels"
    return first, out


def spline_maps(u: np.ndarray, x: np.ndarray, dmax: int) -> list[sp.csr_matrix]:
    """Sparse maps c -> d-th derivative at x of the quartic B-spline with coefficients c on
    the knots u (5-fold at the ends), d = 0..dmax (:func:`spline_bands`)."""
    first, bands = spline_bands(u, x, dmax)
    n, m = u.size + 3, first.size
    indices = (first[:, None] + np.arange(5)[None, :]).ravel()
    indptr = 5 * np.arange(m + 1)
    out = []
    for band in bands:
        M = sp.csr_matrix((band.ravel(), indices.copy(), indptr.copy()), shape=(m, n))
        M.eliminate_zeros()                     # (a node's vanishing B-spline values)
        out.append(M)
    return out


def fit_spline(u: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Coefficients c of the quartic B-spline on the knots u (5-fold at the ends) closest to
    the values y at the points x in least squares: the normal equations, banded (half
    bandwidth 4: a point's five B-splines), by a Cholesky factorisation.  The points must
    determine every coefficient (e.g. Gauss points on every interval: the B-spline basis is
    well conditioned, so the squared condition number of the normal equations costs a few
    digits at most; against a dense least-squares solve <= 5.6e-14 of the largest
    coefficient on random non-uniform grids, tests/test_layers.py)."""
    from scipy.linalg import solveh_banded
    first, bands = spline_bands(u, x, 0)
    B = bands[0]                                  # (m, 5)
    n = u.size + 3
    ab = np.zeros((5, n))                         # upper band: ab[4 + i - j, j] = A[i, j]
    rhs = np.zeros(n)
    for p in range(5):
        rhs += np.bincount(first + p, weights=B[:, p] * y, minlength=n)
        for q in range(p, 5):
            ab[4 + p - q] += np.bincount(first + q, weights=B[:, p] * B[:, q], minlength=n)
    return solveh_banded(ab, rhs, lower=False)


def quartic_basis(grid: Grid) -> sp.csr_matrix:
    """Z with z = Z c: the C^3 piecewise quartics on ``grid`` are exactly the quartic
    B-splines (N + 4 coefficients c, knots at the nodes, 5-fold at the ends).  Written in c
    the continuity equalities hold identically: no free values of a1..a3 where no row
    constrains them (at the two end nodes of the re-timed path every coefficient of a1..a3
    vanishes), which keep a branch-and-bound away from degenerate, badly scaled variables."""
    nodes = spline_maps(grid.u, grid.u, 3)
    Z = np.vstack([m.toarray() for m in nodes]
                  + [spline_maps(grid.u, grid.midpoints(), 4)[4].toarray()])
    # round-off below 1e-13 of each row's largest entry is dropped (per row: the rows of
    # a3 and w scale like h^-3 and h^-4, so one threshold for all would drop real entries
    # of b on a non-uniform grid)
    Z[np.abs(Z) < 1e-13 * np.abs(Z).max(axis=1, keepdims=True)] = 0.0
    return sp.csr_matrix(Z)


@dataclass(frozen=True)
class PiecewiseQuartic:
    """A numeric b(u): node states and interval fourth derivatives."""

    grid: Grid
    z: np.ndarray
    _node_times: dict = field(default_factory=dict, repr=False, compare=False)

    def states(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(b, a1, a2, a3) at the points u: the Taylor polynomial of the interval of each
        point about its left node (the rows of :func:`state_maps`, without the matrix)."""
        b, a1, a2, a3 = self._derivatives(np.asarray(u, dtype=float), 4)
        return b, a1, a2, a3

    def _derivatives(self, u: np.ndarray, count: int) -> list[np.ndarray]:
        N = self.grid.N
        j, tau = self.grid.locate(u)
        coef = [self.z[k * (N + 1): (k + 1) * (N + 1)][j] for k in range(4)]
        coef.append(self.z[4 * (N + 1):][j])
        out = []
        for d in range(count):
            v = coef[4] * tau ** (4 - d) / _FACT[4 - d]
            for k in range(3, d - 1, -1):
                v = v + coef[k] * tau ** (k - d) / _FACT[k - d]
            out.append(v)
        return out

    def time_at_nodes(self, points: int = 16) -> np.ndarray:
        """t(u_j): cumulative int du / sqrt(b) with a ``points``-point Gauss rule per
        interval (b is smooth and positive, so 16 points give round-off accuracy); cached,
        as sampling and time inversion ask for it repeatedly."""
        if points in self._node_times:
            return self._node_times[points]
        ug, wg = self.grid.gauss(points)
        b = self._derivatives(ug, 1)[0]
        if np.any(b <= 0):
            raise ValueError("b(u) is not positive on the grid")
        per = (wg / np.sqrt(b)).reshape(self.grid.N, points).sum(axis=1)
        t = np.concatenate([[0.0], np.cumsum(per)])
        t.setflags(write=False)
        self._node_times[points] = t
        return t

    @property
    def duration(self) -> float:
        return float(self.time_at_nodes()[-1])

    def time(self, u: np.ndarray, points: int = 16) -> np.ndarray:
        """t(u) at arbitrary points."""
        u = np.asarray(u, dtype=float)
        tn = self.time_at_nodes(points)
        j, tau = self.grid.locate(u)
        x, w = _leggauss(points)
        ug = self.grid.u[j][:, None] + tau[:, None] * (x[None, :] + 1) / 2
        b = self._derivatives(ug.ravel(), 1)[0].reshape(ug.shape)
        return tn[j] + (tau[:, None] * w[None, :] / 2 / np.sqrt(b)).sum(axis=1)

    def u_of_t(self, t: np.ndarray) -> np.ndarray:
        """Invert t(u) (monotone): interpolation on a dense table, then Newton steps with
        du/dt = sqrt(b)."""
        t = np.asarray(t, dtype=float)
        ud = np.linspace(0.0, 1.0, 16 * self.grid.N + 1)
        td = self.time(ud)
        u = np.interp(t, td, ud)
        for _ in range(3):
            b = self.states(u)[0]
            u = np.clip(u - (self.time(u) - t) * np.sqrt(b), 0.0, 1.0)
        return u
