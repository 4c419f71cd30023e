"""flextopp's own local NLP solver: a banded primal-dual interior-point method.

The NLP is the one :mod:`flextopp.solvers.ipopt` hands to IPOPT, written without its
lifting (docs/method.md, section 9, "The banded interior-point solver"):

* unknowns: the N + 4 coefficients c of b(u) in the quartic B-spline basis on the grid
  (knots at the nodes, 5-fold at the ends), so every C^3 piecewise quartic is some c and
  the continuity equalities hold identically;
* objective: T = sum_g w_g / sqrt(b(u_g)) [s], the 4-point Gauss rule of every interval;
* rows: lo <= [sqrt(b)] * sum_k C[e, i, k] mu_k(b, a1, a2, a3) <= hi at every evaluation
  point e and joint i of every canonical constraint (scaled by the bound's half-width, as
  :meth:`CanonicalConstraint.scaled` does for IPOPT), and b >= B_MIN at the evaluation and
  Gauss points.

(b, a1, a2, a3) at a point of interval j depend only on c_j .. c_{j+4}, so every row
touches at most 5 consecutive unknowns and the condensed Newton matrix W + J^T Sigma J has
bandwidth 4: one banded Cholesky factorisation per Newton step, O(N) work (LAPACK's
unblocked ``dpbtf2`` and ``dpbtrs`` written out in a numba kernel, so that the inertia
correction's sequence of shifts and the back-solves are one call each; SciPy's LAPACK is
used for the start point's fit only).  Globalisation is IPOPT's filter line search; mu
follows Mehrotra's probing rule with a safeguard and falls back to the monotone
Fiacco-McCormick rule when the KKT error stalls (the Newton step is affine in mu, so the
probe and the step come from one pass); a failed factorisation means wrong inertia and is
retried with a larger diagonal shift.  Infeasibility is decided by a phase-1 problem, entered when the line
search fails (IPOPT's restoration): minimise the summed normalised violation of the rows
with one elastic variable per row bound, eliminated row by row so that its Newton matrix
has the same band; if it converges, or is stationary, with a violation left, the problem is
INFEASIBLE.  When phase 1 fails, a continuation in the bounds (every bound widened by t
times its half-width, a constant start feasible for the widest, t shrunk to 0) is the last
resort before the planner falls back to IPOPT.

Per-point evaluation and assembly (row values, gradients, the 4 x 4 point Hessians and
their 5 x 5 images in the band) run in numba kernels compiled once to numba's on-disk cache
(``cache=True``), see :mod:`flextopp.solvers._banded_kernels`.

A re-solve of the same NLP with rows added at new evaluation points (the planner's
refinement) starts warm: :class:`WarmStart` (``LocalSolution.warm``) carries the final
iterate, the rows shared with the new NLP keep their slacks and multipliers, the added ones
start centred for a small mu (docs/method.md, section 9).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.linalg import lapack

from ..cache import BoundedCache
from ..core.constraints import CanonicalConstraint
from ..core.elastic import SpringForm, SpringRows
from ..core.quantities import LinearForm
from ..core.monomials import INDEX
from ..errors import InvalidInputError
from ..transcription.quartic import Grid, state_maps
from . import _banded_kernels as K
from .base import B_MIN, LocalSolution, SolveOutcome

__all__ = ["BandedSolver", "DEFAULT_OPTIONS", "WarmStart", "banded_solver_for"]

#: options of :class:`BandedSolver` (all optional).  ``tol``: scaled KKT error at which the
#: solve ends (IPOPT's tol; the barrier leaves a bias in T of the order of tol, so 1e-9
#: keeps T within ~1e-7 of the exact local optimum); ``acceptable_tol`` and
#: ``acceptable_iter``: a point whose error stays below acceptable_tol for that many
#: consecutive iterations is accepted when the solve stalls there; ``max_iter``: Newton
#: iterations (phase 1, phase 2 and the bound continuation together; 2000: the
#: continuation of benchmark case 204 took 667, 1279 with a smaller step);
#: ``max_wall_time``: s of wall time; ``mu_init``: first barrier parameter; ``verbose``:
#: print one line per iteration.
DEFAULT_OPTIONS: dict[str, Any] = {
    "tol": 1e-9, "acceptable_tol": 1e-7, "acceptable_iter": 3, "max_iter": 2000,
    "max_wall_time": 1e20, "mu_init": 0.1, "verbose": False,
}

# --- constants of the method (IPOPT's defaults, Waechter & Biegler 2006, where it has one)
_TAU_MIN = 0.99            # fraction-to-boundary parameter tau = max(TAU_MIN, 1 - mu)
_KAPPA_SIGMA = 1e10        # z kept within [mu / (k s), k mu / s] after every step
_BOUND_RELAX = 1e-8        # rows relaxed by this fraction of max(1, |bound|), as IPOPT does
_BOUND_PUSH = 1e-2         # initial slacks at least this far inside their bounds
_KAPPA_D = 1e-5            # damping of slacks with one finite bound
_S_MAX = 100.0             # scaling threshold of the dual and complementarity errors
_GAMMA_THETA = 1e-5        # filter margins
_GAMMA_PHI = 1e-8
_DELTA_SW = 1.0            # switching condition: alpha (-g'd)^S_PHI > DELTA theta^S_THETA
_S_THETA = 1.1
_S_PHI = 2.3
_ETA_PHI = 1e-8            # Armijo factor
_GAMMA_ALPHA = 0.05        # alpha_min safety factor
_MAX_SOC = 4               # second-order corrections per line search, at most
_KAPPA_SOC = 0.99          # ... continued while theta drops by this factor
_MU_SAFE = 0.1             # free mu >= MU_SAFE * min(average complementarity, KKT error)
_SIGMA_MAX = 100.0         # probing: mu <= SIGMA_MAX * average complementarity
_KKT_RED_FACT = 0.9999     # free mode: the KKT error must drop by this factor ...
_KKT_RED_ITERS = 4         # ... against one of the last KKT_RED_ITERS accepted iterates
_MONO_INIT = 0.8           # monotone mode starts at 0.8 * average complementarity
_KAPPA_EPS = 10.0          # monotone: decrease mu once the barrier error <= KAPPA_EPS * mu
_KAPPA_MU = 0.2            # monotone: mu <- min(KAPPA_MU mu, mu^THETA_MU)
_THETA_MU = 1.5
_DELTA_0 = 1e-4            # inertia correction: first shift of the diagonal (IPOPT's)
_DELTA_MIN = 1e-20
_DELTA_MAX = 1e40
_KAPPA_W_MINUS = 1.0 / 3
_KAPPA_W_PLUS = 8.0
_KAPPA_W_PLUS_FIRST = 100.0
#: phase 1 decides "infeasible" when the largest normalised violation at its converged
#: point exceeds this (rows are scaled to half-width 1, so 1e-6 is a millionth of a bound)
_INFEASIBLE_T = 1e-6
#: phase 1 starts every relaxed row this far inside its relaxed bound
_P1_PUSH = 1e-2
#: phase 1 hands over to phase 2 once every row holds to this normalised violation
_P1_DONE = 1e-6
#: phase 1 also decides "infeasible" at a stationary point of its own problem (scaled dual
#: error and complementarity <= the acceptable tolerance for acceptable_iter iterations)
#: where the largest normalised violation of the rows at c is clearly positive, above
#: this; the consistency of its elastic variables (its primal error) does not enter: the
#: violation is measured at c itself
_P1_CLEAR = 1e-3
#: ... or with the dual error <= _P1_DUAL while its objective changes by <= 1e-8 (of
#: max(1, |objective|)) per iteration, or when its line search fails with the dual error
#: <= _P1_DUAL and the last change <= 1e-5 (measured on the randomized benchmark: near its
#: optimum phase 1 sits at mu = mu_min with a dual error alternating between 1e-3 and
#: 1e-9, its objective fixed to 6-10 digits, and its line search fails there)
_P1_DUAL = 1e-3
#: bound continuation (when phase 1 fails): every bound is widened by t times its
#: half-width (one-sided rows: max(1, |bound|)), t starting at twice the smallest largest
#: normalised violation of a constant start (plus _HOM_PAD) and divided by _HOM_FACTOR
#: per step down to _HOM_LAST, then 0
_HOM_PAD = 1e-3
_HOM_FACTOR = 10.0
_HOM_LAST = 1e-3


@dataclass(frozen=True)
class _Structure:
    """The numbers of one grid and set of evaluation points that no bound changes.

    For evaluation point e in interval j_e, (b, a1, a2, a3)(u_e) = SE[e] @ c[j_e:j_e + 5]
    (SE[e] is 4 x 5); for Gauss point g, b(u_g) = SG[g] @ c[j_g:j_g + 5]."""

    n: int
    colE: np.ndarray       # (E,) first coefficient of each evaluation point
    SE: np.ndarray         # (E, 4, 5)
    colG: np.ndarray       # (G,)
    SG: np.ndarray         # (G, 5)
    wG: np.ndarray         # (G,) Gauss weights [u]
    node_maps: tuple[sp.csr_matrix, ...]   # c -> (b, a1, a2, a3) at the nodes, w at mids
    fitG: sp.csr_matrix    # z -> b at the Gauss points (start point fit)


def _spline_maps(u: np.ndarray, x: np.ndarray, dmax: int) -> list[sp.csr_matrix]:
    """Sparse maps c -> d-th derivative at x of the quartic B-spline with coefficients c on
    the knots u (5-fold at the ends), d = 0..dmax.  Derivatives by the exact recurrence on
    the coefficients (a degree-(4 - d) spline on the inner knots), so no dense basis."""
    k = 4
    t = np.concatenate([[u[0]] * k, u, [u[-1]] * k])
    n = t.size - k - 1
    D = sp.identity(n, format="csr")
    out = []
    tt, kk = t, k
    for d in range(dmax + 1):
        if d > 0:
            m = tt.size - kk - 1
            f = kk / (tt[kk + 1: kk + m] - tt[1: m])
            D = (sp.diags([-f, f], [0, 1], shape=(m - 1, m), format="csr") @ D).tocsr()
            tt, kk = tt[1:-1], kk - 1
        out.append(sp.csr_matrix(BSpline.design_matrix(x, tt, kk) @ D))
    return out


def _blocks(maps: list[sp.csr_matrix], col: np.ndarray) -> np.ndarray:
    """Dense (len(col), len(maps), 5) blocks of rows whose nonzeros lie in col .. col + 4."""
    out = np.zeros((col.size, len(maps), 5))
    for d, m in enumerate(maps):
        coo = m.tocoo()
        off = coo.col - col[coo.row]
        keep = (off >= 0) & (off < 5)
        if np.any(np.abs(coo.data[~keep]) > 1e-12 * max(1.0, np.abs(coo.data).max())):
            raise AssertionError("B-spline map wider than 5 coefficients")  # pragma: no cover
        out[coo.row[keep], d, off[keep]] = coo.data[keep]
    return out


def _structure(grid: Grid, eval_u: np.ndarray) -> _Structure:
    u = grid.u
    n = grid.N + 4
    je, _ = grid.locate(eval_u)
    SE = _blocks(_spline_maps(u, eval_u, 3), je)
    ug, wg = grid.gauss()
    jg, _ = grid.locate(ug)
    SG = _blocks(_spline_maps(u, ug, 0), jg)[:, 0, :]
    nodes = _spline_maps(u, u, 3)
    w = _spline_maps(u, grid.midpoints(), 4)[4]
    return _Structure(n=n, colE=je.astype(np.int64), SE=np.ascontiguousarray(SE),
                      colG=jg.astype(np.int64), SG=np.ascontiguousarray(SG),
                      wG=np.ascontiguousarray(wg), node_maps=tuple(nodes) + (w,),
                      fitG=state_maps(grid, ug)[0].tocsr())


#: structures by (grid nodes, evaluation points); bounded: at most _CACHE_MAX entries, the
#: least recently used one is dropped (a plan() uses 1 + its refinements)
_CACHE_MAX = 16
_CACHE: BoundedCache[bytes, _Structure] = BoundedCache(_CACHE_MAX)


def _cached_structure(grid: Grid, eval_u: np.ndarray) -> _Structure:
    key = grid.u.tobytes() + b"|" + np.asarray(eval_u, float).tobytes()
    return _CACHE.get_or_create(key, lambda: _structure(grid, np.asarray(eval_u, float)))


class _Rows:
    """The numbers of one solve: R row families (constraint, joint) at the E evaluation
    points, then b >= B_MIN at the E evaluation and G Gauss points.  Flat row order:
    point-major (row e * R + f), then the E, then the G b-rows."""

    def __init__(self, st: _Structure, constraints: list[CanonicalConstraint]) -> None:
        E = st.colE.size
        C, sq, lo, hi = [], [], [], []
        spring: list[tuple[SpringForm, int]] = []
        slo, shi = [], []
        for c in constraints:
            if isinstance(c.form, SpringForm):
                form, lower, upper = c.scaled_spring()
                for i in range(form.width):
                    if np.isfinite(lower[:, i]).any() or np.isfinite(upper[:, i]).any():
                        spring.append((form, i)); slo.append(lower[:, i])
                        shi.append(upper[:, i])
                if lower.shape[0] != E:
                    raise InvalidInputError("constraints", "rows do not match the solver's "
                                            "evaluation points", value=lower.shape)
                continue
            coeffs, lower, upper = c.scaled()   # equal bounds keep their own scale
            if coeffs.shape[0] != E:
                raise InvalidInputError("constraints", "coefficient arrays do not match the "
                                        "solver's evaluation points", value=coeffs.shape)
            for i in range(coeffs.shape[1]):
                if not (np.isfinite(lower[:, i]).any() or np.isfinite(upper[:, i]).any()):
                    continue        # no bound at any point (transcription/presolve.py)
                C.append(coeffs[:, i, :]); lo.append(lower[:, i]); hi.append(upper[:, i])
                sq.append(bool(c.form.sqrt_b))
        if len(spring) > 1:
            spring, slo, shi = _merge_shifted(spring, slo, shi)
        #: the rows of nonlinear springs (families after the linear ones at every point),
        #: or None: a robot with linear springs is solved exactly as before
        self.spring = SpringRows(spring) if spring else None
        self.R_lin = len(C)
        self.kinds = np.array([int(v) for v in sq] + [2] * len(spring), dtype=np.int64)
        R = len(C)
        lo, hi = lo + slo, hi + shi
        R_all = R + len(spring)
        self.R, self.E, self.G = R_all, E, st.colG.size
        self.C = np.ascontiguousarray(np.array(C).reshape(R, E, 11))
        self.sq = np.array(sq, dtype=np.bool_)
        lo_f = np.array(lo).reshape(R_all, E) if R_all else np.zeros((0, E))
        hi_f = np.array(hi).reshape(R_all, E) if R_all else np.zeros((0, E))
        free = ~np.isfinite(lo_f) & ~np.isfinite(hi_f)
        if free.any():            # a row without bounds: a zero row inside (-1, 1)
            self.C[free[:R]] = 0.0
            if self.spring is not None:
                self.spring_free = np.ascontiguousarray(free[R:].T)
            lo_f = np.where(free, -1.0, lo_f); hi_f = np.where(free, 1.0, hi_f)
        elif self.spring is not None:
            self.spring_free = np.zeros((E, R_all - R), dtype=bool)
        self.any_free = bool(self.spring is not None and self.spring_free.any())
        # point-major: the kernels' inner loops over the families run over contiguous memory
        self.C = np.ascontiguousarray(self.C.transpose(1, 0, 2))
        lo_f, hi_f = lo_f.T, hi_f.T
        nb = E + self.G
        lo_all = np.concatenate([lo_f.ravel(), np.full(nb, B_MIN)])
        hi_all = np.concatenate([hi_f.ravel(), np.full(nb, np.inf)])
        self.hasl = np.isfinite(lo_all)
        self.hasu = np.isfinite(hi_all)
        nl = R_all * E
        rl = np.zeros(lo_all.size); ru = np.zeros(hi_all.size)
        rl[:nl] = _BOUND_RELAX * np.maximum(1.0, np.abs(np.where(self.hasl, lo_all, 0.0)))[:nl]
        ru[:nl] = _BOUND_RELAX * np.maximum(1.0, np.abs(np.where(self.hasu, hi_all, 0.0)))[:nl]
        self.lo = np.where(self.hasl, lo_all - rl, -np.inf)
        self.hi = np.where(self.hasu, hi_all + ru, np.inf)
        self.lo_orig, self.hi_orig = lo_all, hi_all
        self.m = lo_all.size
        self.nl = nl
        #: the linear families' rows within all rows (a nonlinear spring's robot)
        if self.spring is not None:
            grid_rows = np.arange(nl).reshape(E, R_all)
            self.lin_rows = np.concatenate([grid_rows[:, :R].ravel(), np.arange(nl, self.m)])
            self.spring_rows = grid_rows[:, R:]
        self.onlyl = self.hasl & ~self.hasu
        self.onlyu = self.hasu & ~self.hasl


def _merge_shifted(spring: list[tuple[SpringForm, int]], lo: list[np.ndarray],
                   hi: list[np.ndarray]) -> tuple[list[tuple[SpringForm, int]],
                                                 list[np.ndarray], list[np.ndarray]]:
    """Spring families that are one function up to a constant, x_2 = x_1 - d (the two
    motors of an antagonistic pair: their angles and deflections differ by 2p, their
    velocities not at all), as one row with both bounds, max(lo_1, lo_2 + d) <= x_1 <=
    min(hi_1, hi_2 + d): the same feasible set in fewer rows.  A family with no other of
    its kind is kept as it is."""
    one = INDEX["1"]
    keys: dict[tuple, int] = {}
    out: list[tuple[SpringForm, int]] = []
    olo: list[np.ndarray] = []
    ohi: list[np.ndarray] = []
    for (form, j), a, b in zip(spring, lo, hi):
        base = np.array(form.base.coeffs[:, j, :])
        if not form.base.sqrt_b:        # (times sqrt(b) a constant is no constant)
            base[:, one] = 0.0
        z = None if form.zeroth is None or form.zeroth[j] is None else form.zeroth[j]
        key = (base.tobytes(), bool(form.base.sqrt_b),
               *[(None if g is None else (np.ascontiguousarray(g.coeffs[:, j, :]).tobytes(),
                                          bool(g.sqrt_b))) for g in form.inner[1:]],
               np.ascontiguousarray(form.weights[:, j, :]).tobytes(), id(form.springs[j]),
               None if z is None else (id(z.pair), z.side))
        k = keys.get(key)
        if k is None:
            keys[key] = len(out)
            out.append((form, j)); olo.append(np.array(a)); ohi.append(np.array(b))
            continue
        first, fj = out[k]
        d = (np.zeros(a.shape) if form.base.sqrt_b else
             first.base.coeffs[:, fj, one] - form.base.coeffs[:, j, one])
        olo[k] = np.maximum(olo[k], a + d)
        ohi[k] = np.minimum(ohi[k], b + d)
    return out, olo, ohi


# ----------------------------------------------------------------------------- the NLPs
class _Limit(Exception):
    """The iteration or time limit was reached inside a phase."""

    def __init__(self, outcome: SolveOutcome) -> None:
        super().__init__(outcome.value)
        self.outcome = outcome


class _Failure(Exception):
    """The method cannot continue (no positive definite shift was found)."""


def _factor_band(ab: np.ndarray, delta_last: float) -> tuple[np.ndarray, float]:
    """Banded Cholesky factor of ab + delta I for the smallest delta of IPOPT's
    inertia-correction sequence that succeeds: 0 first, then delta_0 (or a third of the last
    nonzero delta), growing 100x the first time and 8x after.  A failed factorisation means
    the condensed matrix is not positive definite, i.e. the KKT matrix has the wrong
    inertia.  (A shift relative to the diagonal was tried: the diagonal of J' Sigma J
    reaches 1e10 near the solution, and the relative shift stalled phase 1.)  The
    factorisation is LAPACK's unblocked dpbtf2 written out in a kernel
    (K.band_factor): the whole shift sequence is one call."""
    cb, delta, ok = K.band_factor(ab, delta_last, _DELTA_0, _DELTA_MIN, _DELTA_MAX,
                                  _KAPPA_W_MINUS, _KAPPA_W_PLUS, _KAPPA_W_PLUS_FIRST)
    if not ok:
        raise _Failure("inertia correction failed: no positive definite shift found")
    return cb, float(delta)


class _MainNLP:
    """min T(c) s.t. lo <= row(c) <= hi: the planning NLP in the B-spline coefficients."""

    def __init__(self, st: _Structure, rw: _Rows) -> None:
        self.st, self.rw = st, rw
        self.n_x, self.m = st.n, rw.m
        self.lo, self.hi, self.hasl, self.hasu = rw.lo, rw.hi, rw.hasl, rw.hasu
        self.onlyl, self.onlyu = rw.onlyl, rw.onlyu
        #: rows linear in c (the b floors): their slack starts at the row value and then
        #: stays equal to it, so b > B_MIN on every trial point
        self.exact = np.zeros(rw.m, dtype=np.bool_)
        self.exact[rw.nl:] = True
        self._delta = self._delta_last = 0.0
        self.mu_init: float | None = None
        self.centred_start = False
        self._last_values: tuple[Any, Any, Any, Any] = (None, None, None, None)

    def c_of(self, x: np.ndarray) -> np.ndarray:
        return x

    def widths(self) -> np.ndarray:
        """Per constraint row (not the b floors): the unit of the bound continuation, the
        half-width of a two-sided row (1 after the scaling), max(1, |bound|) otherwise."""
        rw = self.rw
        lo, hi = rw.lo_orig[: rw.nl], rw.hi_orig[: rw.nl]
        w = hi - lo
        one = np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi),
                                                                             hi, 0.0))))
        return np.where(np.isfinite(w) & (w > 0), 0.5 * np.where(np.isfinite(w), w, 0.0), one)

    def widened(self, d: np.ndarray) -> "_MainNLP":
        """The same NLP with every constraint row's finite bounds moved outwards by d."""
        rw = copy.copy(self.rw)
        nl = rw.nl
        for name, sign in (("lo", -1.0), ("hi", 1.0), ("lo_orig", -1.0), ("hi_orig", 1.0)):
            a = getattr(self.rw, name).copy()
            a[:nl] = a[:nl] + sign * d
            setattr(rw, name, a)
        return _MainNLP(self.st, rw)

    def values(self, x: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Row values and T at x; None where b <= 0 at some point."""
        st, rw = self.st, self.rw
        if rw.spring is not None:
            return self._spring_values(x)
        ok, r, X, bg, f = K.main_values(st.colE, st.SE, st.colG, st.SG, st.wG, rw.C, rw.sq,
                                        x, rw.m)
        v = (r, float(f)) if ok else None
        self._last_values = (x, v, X, bg)
        return v

    def _spring_values(self, x: np.ndarray) -> tuple[np.ndarray, float] | None:
        """values() with the rows of nonlinear springs: the linear rows by the kernel, the
        spring rows from the point states (:class:`~flextopp.core.elastic.SpringRows`)."""
        st, rw = self.st, self.rw
        assert rw.spring is not None
        ok, r_lin, X, bg, f = K.main_values(st.colE, st.SE, st.colG, st.SG, st.wG, rw.C,
                                            rw.sq, x, rw.lin_rows.size)
        v = None
        if ok:
            r = np.empty(rw.m)
            r[rw.lin_rows] = r_lin
            sr = rw.spring
            inner = np.empty(X.shape[0] * sr.C.shape[1])
            K.family_values(sr.C, sr.sq, X, inner)
            with np.errstate(all="ignore"):
                sv = sr.values_from_inner(inner.reshape(X.shape[0], -1))
            r[rw.spring_rows] = np.where(rw.spring_free, 0.0, sv) if rw.any_free else sv
            v = (r, float(f)) if np.all(np.isfinite(sv)) else None
        self._last_values = (x, v, X, bg)
        return v

    def linearize(self, x: np.ndarray, y: np.ndarray | None = None) -> tuple[np.ndarray,
                                                                              float]:
        """Gradients at x (the states and rows of the last values() call are reused when it
        was at this x); the dual residual grad f + J' y and its largest magnitude."""
        st, rw = self.st, self.rw
        lx, lv, X, bg = self._last_values
        if not (lx is x and lv is not None):
            self.values(x)
            lx, lv, X, bg = self._last_values
            if lv is None:  # pragma: no cover - iterates have b > 0
                raise _Failure("linearisation at a point with b <= 0")
        self.X, self.bg, self.r = X, bg, lv[0]
        yy = np.zeros(rw.m) if y is None else y
        if rw.spring is not None:
            return self._spring_linearize(yy)
        self.gr, self.gf, self.gauss_h, rd, mx = K.linearize(
            st.colE, st.SE, st.colG, st.SG, st.wG, rw.C, rw.sq, X, bg, yy, st.n)
        return rd, float(mx)

    def _spring_linearize(self, y: np.ndarray) -> tuple[np.ndarray, float]:
        """linearize() with the rows of nonlinear springs: their gradients and Hessians in
        the states from :class:`~flextopp.core.elastic.SpringRows`, next to the kernel's
        linear rows."""
        st, rw = self.st, self.rw
        assert rw.spring is not None
        y_lin = np.zeros(rw.lin_rows.size)
        self.gr_lin, self.gf, self.gauss_h, _, _ = K.linearize(
            st.colE, st.SE, st.colG, st.SG, st.wG, rw.C, rw.sq, self.X, self.bg, y_lin, st.n)
        sr = rw.spring
        inner = np.empty(self.X.shape[0] * sr.C.shape[1])
        K.family_values(sr.C, sr.sq, self.X, inner)
        iv = inner.reshape(self.X.shape[0], -1)
        h = sr.inverse_jets(iv, 4)
        z = np.ascontiguousarray(sr.zeroth_jets(iv, h))
        _, g, H = K.spring_jet(sr.C, sr.sq, sr.idx, sr.weights, h, z, self.X)
        if rw.any_free:
            free = rw.spring_free
            g = np.where(free[:, :, None], 0.0, g)
            H = np.where(free[:, :, None, None], 0.0, H)
        self.spring_hess = H
        self.spring_grad = g
        self.gr = np.ascontiguousarray(np.concatenate([self.gr_lin, g], axis=1))
        self.r_lin = self.r[rw.lin_rows]
        rd = self.gf + self.jt(y)
        return rd, float(np.max(np.abs(rd)))

    def jt(self, v: np.ndarray) -> np.ndarray:
        st = self.st
        return K.jt_vec(st.colE, st.SE, st.colG, st.SG, self.gr, v, self.rw.E, st.n)

    def j(self, dx: np.ndarray) -> np.ndarray:
        st = self.st
        return K.j_vec(st.colE, st.SE, st.colG, st.SG, self.gr, dx, self.rw.E)

    def band(self, y: np.ndarray, sig: np.ndarray, with_objective: bool = True) -> np.ndarray:
        st, rw = self.st, self.rw
        gh = self.gauss_h if with_objective else np.zeros(st.colG.size)
        if rw.spring is None:
            return K.assemble(st.colE, st.SE, st.colG, st.SG, rw.C, rw.sq, self.X, self.bg,
                              self.gr, self.r, y, sig, gh, st.n)
        li = rw.lin_rows
        ab = K.assemble(st.colE, st.SE, st.colG, st.SG, rw.C, rw.sq, self.X, self.bg,
                        np.ascontiguousarray(self.gr_lin), self.r_lin, y[li], sig[li], gh,
                        st.n)
        ys, ss = y[rw.spring_rows], sig[rw.spring_rows]           # (E, families)
        A = K.spring_blocks(ys, ss, self.spring_grad, self.spring_hess)
        return K.add_point_blocks(st.colE, st.SE, A, ab)

    def factor(self, y: np.ndarray, sig: np.ndarray) -> float:
        self._cb, self._delta = _factor_band(self.band(y, sig), self._delta_last)
        self._delta_last = self._delta or self._delta_last
        return self._delta

    def newton(self, gf: np.ndarray, sig: np.ndarray, rp: np.ndarray, il: np.ndarray,
               iu: np.ndarray, mu: float, kd: float) -> tuple[np.ndarray, np.ndarray]:
        """The Newton step dc for the row right-hand side K.row_rhs(..., mu, kd) and J dc."""
        st = self.st
        return K.newton_step(st.colE, st.SE, st.colG, st.SG, self.gr, self._cb, gf, sig, rp,
                             il, iu, self.onlyl, self.onlyu, mu, kd, self.rw.E)

    def newton_pair(self, gf: np.ndarray, sig: np.ndarray, rp: np.ndarray, il: np.ndarray,
                    iu: np.ndarray, kd: float) -> tuple[np.ndarray, ...]:
        """(dc0, dc1, J dc0, J dc1) with dc(mu) = dc0 + mu dc1 the Newton step of newton()."""
        st = self.st
        return K.newton_pair(st.colE, st.SE, st.colG, st.SG, self.gr, self._cb, gf, sig, rp,
                             il, iu, self.onlyl, self.onlyu, kd, self.rw.E)


class _ElasticNLP:
    """Phase 1: min sum_k v_k over x = (c, v) s.t. sigma_k (row(c) - bound_k) + v_k >= 0
    and v_k >= 0 for every finite bound k of every constraint row (a two-sided row gives
    two), and b(c) >= B_MIN (not relaxed): the summed normalised violation (rows are
    scaled to half-width 1), as in IPOPT's restoration phase.  Each v_k appears in its own
    two rows only, so it is eliminated row by row: the Newton matrix stays the banded
    c-block, with the row weight Sigma_r Sigma_v / (Sigma_r + Sigma_v)."""

    def __init__(self, main: _MainNLP) -> None:
        rw = main.rw
        self.main = main
        nl = rw.nl
        idx = np.arange(nl)
        low = idx[rw.hasl[:nl]]
        up = idx[rw.hasu[:nl]]
        self.orig = np.concatenate([low, up])
        self.sign = np.concatenate([np.ones(low.size), -np.ones(up.size)])
        self.bnd = np.concatenate([rw.lo_orig[low], rw.hi_orig[up]])
        self.k = self.orig.size
        self.nb = rw.m - nl
        self.nl = nl
        self.n_c = main.n_x
        self.n_x = main.n_x + self.k
        # rows: relaxed rows (k), b floors (nb), v >= 0 (k); all with lower bounds only
        self.m = 2 * self.k + self.nb
        self.lo = np.concatenate([np.zeros(self.k), rw.lo[nl:], np.zeros(self.k)])
        self.hi = np.full(self.m, np.inf)
        self.hasl = np.ones(self.m, dtype=np.bool_)
        self.hasu = np.zeros(self.m, dtype=np.bool_)
        self.onlyl = self.hasl.copy()
        self.onlyu = self.hasu.copy()
        self.exact = np.zeros(self.m, dtype=np.bool_)
        self.exact[self.k:] = True           # b floors and v >= 0 are linear
        self._delta = self._delta_last = 0.0
        self.mu_init: float | None = None
        self.centred_start = True
        self._m_main = rw.m

    def c_of(self, x: np.ndarray) -> np.ndarray:
        return x[: self.n_c]

    def violations(self, c: np.ndarray, r_main: np.ndarray) -> np.ndarray:
        """Normalised violation of every relaxed row (negative: satisfied)."""
        return -self.sign * (r_main[self.orig] - self.bnd)

    def start(self, c: np.ndarray) -> np.ndarray | None:
        """x0 = (c, v0), v0 = the violation plus 0.01, so every row is 0.01 inside."""
        v = self.main.values(c)
        if v is None:
            return None
        return np.concatenate([c, np.maximum(self.violations(c, v[0]), 0.0) + _P1_PUSH])

    def values(self, x: np.ndarray) -> tuple[np.ndarray, float] | None:
        vm = self.main.values(x[: self.n_c])
        if vm is None:
            return None
        r, v = vm[0], x[self.n_c:]
        rows = np.concatenate([self.sign * (r[self.orig] - self.bnd) + v, r[self.nl:], v])
        return rows, float(np.sum(v))

    def linearize(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
        self.main.linearize(x[: self.n_c])
        self.gf = np.concatenate([np.zeros(self.n_c), np.ones(self.k)])
        rd = self.gf + self.jt(y)
        return rd, float(np.max(np.abs(rd)))

    def _to_main(self, w_rel: np.ndarray, w_b: np.ndarray) -> np.ndarray:
        """A vector over the main rows from one over the relaxed rows and the floors."""
        out = np.bincount(self.orig, weights=self.sign * w_rel, minlength=self._m_main)
        out[self.nl:] += w_b
        return out

    def jt(self, w: np.ndarray) -> np.ndarray:
        k, nb = self.k, self.nb
        wr, wb, wv = w[:k], w[k: k + nb], w[k + nb:]
        return np.concatenate([self.main.jt(self._to_main(wr, wb)), wr + wv])

    def j(self, dx: np.ndarray) -> np.ndarray:
        jm = self.main.j(dx[: self.n_c])
        dv = dx[self.n_c:]
        return np.concatenate([self.sign * jm[self.orig] + dv, jm[self.nl:], dv])

    def factor(self, y: np.ndarray, sig: np.ndarray) -> float:
        k, nb = self.k, self.nb
        sr, sb, sv = sig[:k], sig[k: k + nb], sig[k + nb:]
        self._D = sr + sv
        self._sr = sr
        eff = sr * sv / self._D
        ym = self._to_main(y[:k], np.zeros(nb))
        sm = np.bincount(self.orig, weights=eff, minlength=self._m_main)
        sm[self.nl:] += sb
        self._cb, self._delta = _factor_band(self.main.band(ym, sm, with_objective=False),
                                             self._delta_last)
        self._delta_last = self._delta or self._delta_last
        return self._delta

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        rc, rv = rhs[: self.n_c], rhs[self.n_c:]
        w = self._sr * rv / self._D
        dc = K.band_solve(self._cb, rc - self.main.jt(self._to_main(w, np.zeros(self.nb))))
        jm = self.main.j(dc)
        dv = (rv - self._sr * self.sign * jm[self.orig]) / self._D
        return np.concatenate([dc, dv])

    def newton(self, gf: np.ndarray, sig: np.ndarray, rp: np.ndarray, il: np.ndarray,
               iu: np.ndarray, mu: float, kd: float) -> tuple[np.ndarray, np.ndarray]:
        v = K.row_rhs(sig, rp, il, iu, self.onlyl, self.onlyu, mu, kd)
        dx = self.solve(-gf - self.jt(v))
        return dx, self.j(dx)

    def newton_pair(self, gf: np.ndarray, sig: np.ndarray, rp: np.ndarray, il: np.ndarray,
                    iu: np.ndarray, kd: float) -> tuple[np.ndarray, ...]:
        dx0, j0 = self.newton(gf, sig, rp, il, iu, 0.0, kd)
        dx1, j1 = self.newton(np.zeros(gf.size), sig, np.zeros(rp.size), il, iu, 1.0, kd)
        return dx0, dx1, j0, j1


@dataclass
class _Exit:
    outcome: SolveOutcome
    x: np.ndarray
    message: str
    kkt: float = float("nan")


@dataclass(frozen=True)
class WarmStart:
    """The final iterate of an optimal phase-2 solve, for a warm start of the same NLP with
    rows added at new evaluation points (the planner's refinement, docs/method.md §9): the
    grid and evaluation points it belongs to, the row families' signature and bounds (a
    row is carried over only where its point, family and bounds are the same), the
    coefficients c, and per row the slack and the multipliers (the gaps follow from the
    slack); mu its barrier parameter."""

    grid_u: np.ndarray
    eval_u: np.ndarray
    sq: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    c: np.ndarray
    s: np.ndarray
    y: np.ndarray
    zl: np.ndarray
    zu: np.ndarray
    mu: float


#: a warm start begins at mu = max(_WARM_MU, the previous final mu) (free mode re-probes
#: mu at the first iteration); the carried-over rows keep their slacks and multipliers
_WARM_MU = 1e-9
#: the added rows start at the usual slacks (pushed inside their bounds) with multipliers
#: centred for _WARM_NEW_MU, z = _WARM_NEW_MU / gap (why this value, measured: docs/method.md §9)
_WARM_NEW_MU = 3e-5
#: the slacks of the carried rows start at least this far (scaled rows: bound half-width 1)
#: inside their bounds (why this value, measured: docs/method.md §9)
_WARM_PUSH = 1e-3


# ----------------------------------------------------------------------------- the solver
class BandedSolver:
    """The banded interior-point solver for one structure (grid, evaluation points);
    :meth:`solve` takes the numbers of the canonical constraints and a start z0
    (piecewise-quartic layout of :mod:`flextopp.transcription.quartic`)."""

    name = "banded"

    def __init__(self, grid: Grid, eval_u: np.ndarray, options: dict | None = None) -> None:
        unknown = set(options or {}) - set(DEFAULT_OPTIONS)
        if unknown:
            # (no case-file key or PlanOptions field reaches these: plan.ipopt goes to IPOPT,
            # which plan.solver = "ipopt" uses throughout)
            raise InvalidInputError("options", f"unknown banded-solver option(s) "
                                    f"{sorted(unknown)}; known: {sorted(DEFAULT_OPTIONS)}",
                                    value=dict(options or {}))
        self.options = {**DEFAULT_OPTIONS, **(options or {})}
        self.grid = grid
        self.eval_u = np.asarray(eval_u, dtype=float)
        self._st = _cached_structure(grid, self.eval_u)
        self._iters = 0
        self._deadline = 0.0
        #: (nlp, x, s, sl, su, y, zl, zu, mu) of the last optimal exit of phase 2
        self._final: tuple | None = None

    # ------------------------------------------------------------------ public
    def solve(self, constraints: list[CanonicalConstraint], z0: np.ndarray,
              warm: object | None = None) -> LocalSolution:
        """Solve from z0; the outcome, the solution in the z layout, T [s], iterations
        (Newton steps of both phases), wall time [s] and a message.  ``warm``: the
        :class:`WarmStart` of an earlier optimal solve (``LocalSolution.warm``) of this NLP
        with fewer evaluation points; its iterate is the start where it matches (same grid,
        row families and bounds at the shared points), z0 otherwise.  A warm start that
        does not end optimal is followed by a cold solve from z0."""
        t0 = time.perf_counter()
        self._deadline = t0 + float(self.options["max_wall_time"])
        self._iters = 0
        self._final = None
        with K.blas_single_thread():
            main = _MainNLP(self._st, _Rows(self._st, constraints))
            start = self._warm_rows(main, warm) if isinstance(warm, WarmStart) else None
            outcome = None
            if start is not None:
                try:
                    ex = self._ipm(main, start[0], float(self.options["tol"]), warm=start[1:])
                    outcome, c, msg = ex.outcome, ex.x, ex.message + " (warm start)"
                except _Limit as lim:
                    outcome, c, msg = lim.outcome, self._last, f"{lim.outcome.value} " \
                        f"after {self._iters} iterations (warm start)"
                except _Failure:
                    outcome = None
                if outcome is not SolveOutcome.OPTIMAL and outcome not in (
                        SolveOutcome.TIME_LIMIT, SolveOutcome.ITERATION_LIMIT):
                    outcome = None
                    self._final = None
            if outcome is None:
                outcome, c, msg = self._run(main, np.asarray(z0, dtype=float))
            z = self.z_of(c)
            v = main.values(c)
        obj = float("nan") if v is None else v[1]
        ws = None
        if outcome is SolveOutcome.OPTIMAL and self._final is not None and \
                self._final[0] is main:
            rw = main.rw
            ws = WarmStart(self.grid.u, self.eval_u, rw.kinds, rw.lo, rw.hi,
                           *self._final[1:])
        return LocalSolution(outcome, z, obj, self._iters, time.perf_counter() - t0, msg,
                             self.name, ws)

    def _warm_rows(self, main: _MainNLP, w: WarmStart) -> tuple | None:
        """(c, s, y, zl, zu, carried, mu) for main from w: the rows of w's points
        carried over (their slack and multipliers), ``carried`` marking them; None
        when w belongs to another grid or set of row families, or any shared row's bounds
        differ."""
        rw = main.rw
        if not (w.grid_u.shape == self.grid.u.shape and np.array_equal(w.grid_u, self.grid.u)
                and np.array_equal(w.sq, rw.kinds) and w.c.size == main.n_x):
            return None
        Eo, R, E = w.eval_u.size, rw.R, rw.E
        order = np.argsort(w.eval_u, kind="stable")
        pos = np.clip(np.searchsorted(w.eval_u[order], self.eval_u), 0, max(Eo - 1, 0))
        cand = order[pos] if Eo else np.zeros(E, dtype=np.int64)
        hit = (w.eval_u[cand] == self.eval_u) if Eo else np.zeros(E, dtype=bool)
        if not hit.any():
            return None
        e_new = np.nonzero(hit)[0]
        e_old = cand[hit]
        f = np.arange(R)
        new_rows = np.concatenate([(e_new[:, None] * R + f[None, :]).ravel(), rw.nl + e_new,
                                   rw.nl + E + np.arange(rw.G)])
        nl_o = Eo * R
        old_rows = np.concatenate([(e_old[:, None] * R + f[None, :]).ravel(), nl_o + e_old,
                                   nl_o + Eo + np.arange(rw.G)])
        if old_rows.size and old_rows.max() >= w.s.size:
            return None
        if not (np.array_equal(rw.lo[new_rows], w.lo[old_rows])
                and np.array_equal(rw.hi[new_rows], w.hi[old_rows])):
            return None
        m = rw.m
        carried = np.zeros(m, dtype=np.bool_)
        carried[new_rows] = True
        out = []
        for a in (w.s, w.y, w.zl, w.zu):
            b = np.zeros(m)
            b[new_rows] = a[old_rows]
            out.append(b)
        return (w.c.copy(), *out, carried, max(_WARM_MU, float(w.mu)))

    def z_of(self, c: np.ndarray) -> np.ndarray:
        """The piecewise-quartic state vector z of the spline with coefficients c."""
        return np.concatenate([mp @ c for mp in self._st.node_maps])

    def c_of(self, z: np.ndarray) -> np.ndarray:
        """Coefficients c of the quartic B-spline closest to the b(u) of z at the Gauss
        points (least squares; exact when z is a C^3 piecewise quartic)."""
        st = self._st
        ab = K.band_gauss(st.colG, st.SG, np.ones(st.colG.size), st.n)
        rhs = K.scatter_gauss(st.colG, st.SG, st.fitG @ z, st.n)
        cb, info = lapack.dpbtrf(ab, lower=1)
        if info != 0:  # pragma: no cover - the Gauss collocation matrix has full rank
            raise _Failure("B-spline fit failed")
        return lapack.dpbtrs(cb, rhs, lower=1)[0]

    # ------------------------------------------------------------------ driver
    def _run(self, main: _MainNLP, z0: np.ndarray) -> tuple[SolveOutcome, np.ndarray, str]:
        st = self._st
        c = self.c_of(z0)
        # b > 0 at every point is what sqrt(b) and 1/sqrt(b) need; lift a start whose b
        # reaches the floor by a constant (B-splines sum to one: derivatives unchanged)
        X = K.point_states(st.colE, st.SE, c)
        bmin = min(float(np.min(X[:, 0])), float(np.min(K.gauss_b(st.colG, st.SG, c))))
        if not np.all(np.isfinite(c)):
            c = np.ones(st.n)
        elif bmin < 1e3 * B_MIN:
            c = c + (1e3 * B_MIN - bmin) + 1e-6
        self._last = c
        try:
            outcome, x, msg = self._attempt(main, c)
            if outcome is not SolveOutcome.FAILURE:
                return outcome, x, msg
            # phase 1 failed: a bound continuation from a constant start
            return self._continuation(main, msg)
        except _Limit as lim:
            return lim.outcome, self._last, f"{lim.outcome.value} after {self._iters} " \
                "iterations"
        except _Failure as f:
            return SolveOutcome.FAILURE, self._last, str(f)

    def _attempt(self, main: _MainNLP, c: np.ndarray) -> tuple[SolveOutcome, np.ndarray, str]:
        """Phase 2 from c, feasible or not (IPOPT's way: the filter accepts infeasible
        iterates); when its line search fails, phase 1 decides from the start point:
        infeasible, or a feasible point to restart phase 2 from (at most 3 times).  A
        failure of the method is returned as FAILURE; limits raise _Limit."""
        start = c
        try:
            for attempt in range(3):
                ex = self._ipm(main, c, float(self.options["tol"]))
                if ex.outcome is not SolveOutcome.FAILURE or ex.message != "line search failed":
                    return ex.outcome, ex.x, ex.message
                ok, c, msg = self._feasible(main, start if attempt == 0 else ex.x)
                if not ok:
                    return SolveOutcome.INFEASIBLE, c, msg
            return SolveOutcome.FAILURE, c, "line search failed after 3 restarts"
        except _Failure as f:
            return SolveOutcome.FAILURE, self._last, str(f)

    def _continuation(self, main: _MainNLP, why: str) -> tuple[SolveOutcome, np.ndarray, str]:
        """Bound continuation: the constant b with the smallest largest normalised violation
        v (the largest such b on ties) is feasible once every bound is widened by
        t = 2 v + _HOM_PAD (in units of main.widths()); solve that NLP, then shrink t by
        _HOM_FACTOR per step, each solve from the previous solution, to 0.  A step that
        fails is retried halfway back to the last solved t (at most 3 times).  INFEASIBLE
        at some t >= 0 means the NLP itself is infeasible (widening only adds points)."""
        w = main.widths()
        rw, nl = main.rw, main.rw.nl
        best: tuple[float, np.ndarray] | None = None
        for p in range(6, -16, -1):
            c = np.full(main.n_x, 4.0 ** p)
            v = main.values(c)
            if v is None or float(np.min(v[0][nl:])) < 1e3 * B_MIN:
                continue
            r = v[0][:nl]
            viol = np.maximum(np.where(rw.hasl[:nl], rw.lo_orig[:nl] - r, 0.0),
                              np.where(rw.hasu[:nl], r - rw.hi_orig[:nl], 0.0))
            vmax = float(np.max(viol / w, initial=0.0))
            if best is None or vmax < best[0] - 1e-6:
                best = (vmax, c)
        if best is None:  # pragma: no cover - a constant b = 4^-15 is above the floor
            return SolveOutcome.FAILURE, self._last, why
        t = 2.0 * best[0] + _HOM_PAD
        x, t_ok, fails, steps = best[1], None, 0, 0
        while True:
            steps += 1
            sub = main if t == 0.0 else main.widened(t * w)
            outcome, xn, msg = self._attempt(sub, x)
            if outcome is SolveOutcome.OPTIMAL:
                x, t_ok = xn, t
                if t == 0.0:
                    return outcome, x, f"{msg} (bound continuation, {steps} steps, after: " \
                        f"{why})"
                t = t / _HOM_FACTOR if t / _HOM_FACTOR > _HOM_LAST else 0.0
            elif outcome is SolveOutcome.INFEASIBLE:
                return outcome, xn, msg + ("" if t == 0.0 else f" (every bound widened by "
                                           f"{t:.3g} of its half-width)")
            else:
                fails += 1
                if t_ok is None or fails > 3:
                    return outcome, xn, f"{msg} (bound continuation at t = {t:.3g}, after: " \
                        f"{why})"
                t = 0.5 * (t_ok + t)

    def _feasible(self, main: _MainNLP, c: np.ndarray) -> tuple[bool, np.ndarray, str]:
        """Phase 1 from c: (True, a point whose rows hold to _P1_DONE, message), or (False,
        the least infeasible c found, message) when phase 1 converges with a largest
        normalised violation above _INFEASIBLE_T."""
        p1 = _ElasticNLP(main)
        # start from the time scaling lam * b(u) of c with the smallest summed violation
        # (a constant-speed start far below the feasible speeds makes phase 1 crawl)
        # (only scalings that keep b above its floor, nearest to 1 on ties: at tiny b every
        # acceleration-level row is its static value, so the sum is flat there)
        best = (np.inf, c)
        for p in sorted(range(-8, 9), key=abs):
            lam = 4.0 ** p
            v = main.values(lam * c)
            if v is not None and float(np.min(v[0][main.rw.nl:])) >= 1e3 * B_MIN:
                tot = float(np.sum(np.maximum(p1.violations(lam * c, v[0]), 0.0)))
                if tot < best[0] * (1 - 1e-9):
                    best = (tot, lam * c)
        c = best[1]
        x0 = p1.start(c)
        if x0 is None:  # pragma: no cover - callers pass points with b > 0
            raise _Failure("phase 1 needs b > 0 at its start")
        nc = p1.n_c

        def worst(x: np.ndarray) -> float:
            v = main.values(x[:nc])
            return float("inf") if v is None else float(np.max(p1.violations(x[:nc], v[0]),
                                                               initial=0.0))

        ex = self._ipm(p1, x0, float(self.options["tol"]),
                       stop=lambda x, r: float(np.max(x[nc:], initial=0.0)) < _P1_DONE
                       and worst(x) < _P1_DONE,
                       stationary=lambda x: worst(x) > _P1_CLEAR)
        c1 = ex.x[:nc]
        t = worst(ex.x)
        if ex.message == "stop" or t <= _INFEASIBLE_T:
            return True, c1, "feasible"
        if ex.message == "stationary":
            v1 = main.values(c1)
            tot = float("nan") if v1 is None else \
                float(np.sum(np.maximum(p1.violations(c1, v1[0]), 0.0)))
            return False, c1, f"infeasible: phase 1 reached a stationary point with the " \
                f"largest normalised bound violation {t:.3g} (summed {tot:.3g})"
        if ex.outcome is SolveOutcome.OPTIMAL:
            return False, c1, f"infeasible: phase 1 converged with the largest normalised " \
                f"bound violation {t:.3g} (summed {float(np.sum(ex.x[nc:])):.3g})"
        raise _Failure(f"phase 1 failed: {ex.message}")

    def _tick(self) -> None:
        self._iters += 1
        if self._iters > int(self.options["max_iter"]):
            raise _Limit(SolveOutcome.ITERATION_LIMIT)
        if time.perf_counter() > self._deadline:
            raise _Limit(SolveOutcome.TIME_LIMIT)

    # ------------------------------------------------------------------ the method
    def _ipm(self, nlp: Any, x: np.ndarray, tol: float, stop: Any = None,
             stationary: Any = None, warm: tuple | None = None) -> _Exit:
        """IPOPT's primal-dual filter line-search method (Waechter & Biegler 2006) on
        min f(x) s.t. lo <= row(x) <= hi with slacks on every row, the slacks and bound
        multipliers condensed into the diagonal Sigma of W + J' Sigma J (banded).
        ``stop(x, r)``: end with message "stop" when true; ``stationary(x)``: phase 1's
        infeasibility test, asked once the complementarity has stayed <= acceptable_tol and
        the dual error <= acceptable_tol (or <= _P1_DUAL with the objective fixed to 1e-8)
        for acceptable_iter iterations, or when the line search fails with complementarity
        <= acceptable_tol and dual error <= _P1_DUAL; ends with message "stationary" when
        true.  ``warm``: (s, y, zl, zu, carried, mu) from :meth:`_warm_rows`:
        the carried rows start from those values, the others as usual, mu from the last."""
        o = self.options
        acc_tol = float(o["acceptable_tol"])
        n_acc = int(o["acceptable_iter"])
        verbose = bool(o["verbose"])
        m = nlp.m
        hasl, hasu, lo, hi = nlp.hasl, nlp.hasu, nlp.lo, nlp.hi
        onlyl, onlyu = nlp.onlyl, nlp.onlyu
        kd = _KAPPA_D
        v = nlp.values(x)
        if v is None:  # pragma: no cover - callers pass points with b > 0
            raise _Failure("start point with b <= 0")
        r, f = v
        # slacks: the row values pushed inside their bounds (IPOPT's bound_push and
        # bound_frac); the exact (linear) rows keep s = row value
        lo0 = np.where(hasl, lo, 0.0)
        hi0 = np.where(hasu, hi, 0.0)
        width = np.where(hasl & hasu, hi0 - lo0, np.inf)
        pl = np.minimum(_BOUND_PUSH * np.maximum(1.0, np.abs(lo0)), _BOUND_PUSH * width)
        pu = np.minimum(_BOUND_PUSH * np.maximum(1.0, np.abs(hi0)), _BOUND_PUSH * width)
        s = np.minimum(np.maximum(r, np.where(hasl, lo0 + pl, -np.inf)),
                       np.where(hasu, hi0 - pu, np.inf))
        s = np.where(nlp.exact, r, s)
        sl = np.where(hasl, s - lo0, 1.0)
        su = np.where(hasu, hi0 - s, 1.0)
        mu = float(o["mu_init"]) if nlp.mu_init is None else float(nlp.mu_init)
        _, _, logsum, dampsum = K.row_trial(r, s, np.zeros(m), 0.0, sl, su, hasl, hasu,
                                            onlyl, onlyu)
        if nlp.centred_start:
            # multipliers on the central path of mu (phase 1: thousands of rows against
            # one objective gradient, so z = 1 would swamp it)
            zl = np.where(hasl, mu / sl, 0.0)
            zu = np.where(hasu, mu / su, 0.0)
        else:                               # IPOPT's bound_mult_init_val
            zl = np.where(hasl, 1.0, 0.0)
            zu = np.where(hasu, 1.0, 0.0)
        y = zu - zl
        if warm is not None:
            ws, wy, wzl, wzu, carried, mu = warm
            keep = carried & ~nlp.exact   # the exact rows keep s = row value
            s = np.where(keep, ws, s)
            # the added rows: multipliers centred for _WARM_NEW_MU (not z = 1: a one-sided
            # row then starts with y = -+1 and a complementarity of its whole gap, and the
            # step lengths stayed near 0 for 20 iterations on panda-sea ED)
            zl = np.where(keep, wzl, np.where(hasl, _WARM_NEW_MU / sl, 0.0))
            zu = np.where(keep, wzu, np.where(hasu, _WARM_NEW_MU / su, 0.0))
            y = np.where(keep, wy, zu - zl)
            keep_b = carried & nlp.exact  # ... but their multipliers are carried over
            y = np.where(keep_b, wy, y)
            zl = np.where(keep_b, wzl, zl)
            # the carried rows' slacks at least _WARM_PUSH inside their bounds (the
            # multipliers kept): at the previous optimum the active rows' gaps are ~1e-10,
            # and the step that meets the added rows moves them by more, so the
            # fraction-to-boundary rule cut the first steps to alpha ~ 1e-4
            gap = np.minimum(_WARM_PUSH, 0.5 * width)
            s = np.where(keep, np.minimum(np.maximum(s, np.where(hasl, lo0 + gap, -np.inf)),
                                          np.where(hasu, hi0 - gap, np.inf)), s)
            sl = np.where(hasl, s - lo0, 1.0)
            su = np.where(hasu, hi0 - s, 1.0)
            _, _, logsum, dampsum = K.row_trial(r, s, np.zeros(m), 0.0, sl, su, hasl, hasu,
                                                onlyl, onlyu)
        mu_min = tol / 100.0
        theta0 = float(np.sum(np.abs(r - s)))
        theta_max = 1e4 * max(1.0, theta0)
        theta_min = 1e-4 * max(1.0, theta0)
        filt: list[tuple[float, float]] = [(theta_max, -np.inf)]
        free = True
        refs: list[float] = []
        mu_max = -1.0
        acc_count = 0
        stat_count = 0
        f_prev = f_last = np.inf
        kkt_switch = np.inf
        while True:
            if stop is not None and stop(x, r):
                return _Exit(SolveOutcome.OPTIMAL, x, "stop")
            self._tick()
            self._last = nlp.c_of(x)
            rd, rd_max = nlp.linearize(x, y)
            gf = nlp.gf
            rp = r - s
            sy, sz, mrs, e_prim, theta, mc, scm, mcm, nb = K.row_stats(
                y, zl, zu, sl, su, r, s, hasl, hasu, mu)
            avg = scm / max(1, nb)
            sd = max(_S_MAX, (sy + sz) / max(1, m + nb)) / _S_MAX
            sc = max(_S_MAX, sz / max(1, nb)) / _S_MAX
            e_dual = max(rd_max, mrs) / sd
            e_comp = mc / sc
            E0 = max(e_dual, e_prim, e_comp)
            if verbose:
                print(f"{self._iters:4d} f={f:.10f} pr={e_prim:.2e} du={e_dual:.2e} "
                      f"co={e_comp:.2e} mu={mu:.2e} {'free' if free else 'mono'} "
                      f"d={nlp._delta:.1e}")
            acc_count = acc_count + 1 if E0 <= acc_tol else 0
            if E0 <= tol or acc_count >= n_acc:
                if stop is None:
                    self._final = (nlp, x.copy(), s.copy(), y.copy(), zl.copy(), zu.copy(),
                                   mu)
                return _Exit(SolveOutcome.OPTIMAL, x,
                             "optimal" if E0 <= tol else "solved to acceptable level", E0)
            if stationary is not None:
                flat = abs(f - f_prev) <= 1e-8 * max(1.0, abs(f))
                near = e_comp <= acc_tol and (e_dual <= acc_tol or (e_dual <= _P1_DUAL and flat))
                stat_count = stat_count + 1 if near else 0
                f_last, f_prev = f_prev, f
                if stat_count >= n_acc and stationary(x):
                    return _Exit(SolveOutcome.INFEASIBLE, x, "stationary", E0)
            if mu_max < 0:
                mu_max = 1e3 * max(avg, mu)
            # ---- barrier parameter: free mode (probing) unless the KKT error stalls
            if free:
                if len(refs) >= _KKT_RED_ITERS and \
                        not any(E0 <= _KKT_RED_FACT * q for q in refs):
                    free = False
                    kkt_switch = E0
                    mu = float(min(max(_MONO_INIT * avg, mu_min), mu_max))
                    filt = [(theta_max, -np.inf)]
            elif E0 <= _KKT_RED_FACT * kkt_switch and mu <= _KAPPA_EPS * avg and \
                    E0 > acc_tol:
                # (below acceptable_tol the monotone mode finishes: a new probe there
                # raised the dual error from 1e-9 to 4e-5 on qb-2dof ED and took 3 more
                # iterations)
                free = True
                refs = []
            if not free:
                # Fiacco-McCormick: decrease mu while the barrier problem is solved
                while mu > mu_min:
                    mcm = K.row_stats(y, zl, zu, sl, su, r, s, hasl, hasu, mu)[7]
                    if max(e_dual, e_prim, mcm / sc) > _KAPPA_EPS * mu:
                        break
                    mu = max(mu_min, min(_KAPPA_MU * mu, mu ** _THETA_MU))
                    filt = [(theta_max, -np.inf)]
            # ---- Newton matrix W + J' Sigma J (banded) and its factor
            sig, il, iu = K.row_sigma(zl, zu, sl, su, hasl, hasu)
            nlp.factor(y, sig)

            def direction(mu_: float, tau_: float, rp_: np.ndarray) -> tuple:
                dx, jdc = nlp.newton(gf, sig, rp_, il, iu, mu_, kd)
                return (dx,) + K.row_recover(jdc, rp_, sig, y, sl, su, il, iu, zl, zu,
                                             hasl, hasu, onlyl, onlyu, mu_, kd, tau_)

            if free:
                # Mehrotra's probing: the affine-scaling step predicts the complementarity
                # mu_aff, sigma = (mu_aff / avg)^3; mu is kept above a fraction of
                # min(avg, KKT error) so that it does not collapse while the dual
                # infeasibility is still large
                pair = nlp.newton_pair(gf, sig, rp, il, iu, kd)
                mu_aff = K.affine_mu(pair[2], rp, sl, su, il, iu, zl, zu, hasl, hasu)
                sigma = min(_SIGMA_MAX, (max(mu_aff, 0.0) / avg) ** 3) if avg > 0 else 0.0
                mu_new = max(sigma * avg, _MU_SAFE * min(avg, E0))
                mu_new = float(min(max(mu_new, mu_min), mu_max))
                if mu_new != mu:
                    filt = [(theta_max, -np.inf)]
                mu = mu_new
            tau = max(_TAU_MIN, 1.0 - mu)
            if free:
                # the step for the chosen mu from the probe's two parts (affine in mu)
                dx = K.combine(pair[0], pair[1], mu)
                ds, dy, dzl, dzu, a_max, a_z, gbar = K.row_recover(
                    K.combine(pair[2], pair[3], mu), rp, sig, y, sl, su, il, iu, zl, zu, hasl,
                    hasu, onlyl, onlyu, mu, kd, tau)
            else:
                dx, ds, dy, dzl, dzu, a_max, a_z, gbar = direction(mu, tau, rp)
            # ---- filter line search on (theta, barrier function phi)
            phi = f - mu * logsum + kd * mu * dampsum
            gphi_d = float(gf @ dx) + gbar
            a_min = _GAMMA_THETA
            if gphi_d < 0:
                a_min = min(a_min, _GAMMA_PHI * theta / -gphi_d)
                if theta <= theta_min:
                    a_min = min(a_min, _DELTA_SW * theta ** _S_THETA / (-gphi_d) ** _S_PHI)
            a_min *= _GAMMA_ALPHA

            def trial(alpha_: float, dx_: np.ndarray, ds_: np.ndarray,
                      alpha_ref: float) -> tuple[int, Any]:
                """0: rejected, 1: accepted by the filter, 2: accepted by Armijo (f-type);
                and the trial point (x, rows, f, theta) where b > 0."""
                xt = x + alpha_ * dx_
                vt = nlp.values(xt)
                if vt is None:
                    return 0, None
                rt, ft = vt
                ok, tht, lg, dp = K.row_trial(rt, s, ds_, alpha_, sl, su, hasl, hasu, onlyl,
                                              onlyu)
                pht = ft - mu * lg + kd * mu * dp
                point = (xt, rt, ft, tht, lg, dp)
                if not (ok and np.isfinite(pht) and tht <= theta_max) or \
                        not all(tht < tf or pht < pf for tf, pf in filt):
                    return 0, point
                if theta <= theta_min and gphi_d < 0 and \
                        alpha_ref * (-gphi_d) ** _S_PHI > _DELTA_SW * theta ** _S_THETA:
                    return (2 if pht <= phi + _ETA_PHI * alpha_ref * gphi_d else 0), point
                if tht <= (1 - _GAMMA_THETA) * theta or pht <= phi - _GAMMA_PHI * theta:
                    return 1, point
                return 0, point

            alpha = a_max
            verdict, point = 0, None
            first = True
            while alpha >= a_min:
                verdict, point = trial(alpha, dx, ds, alpha)
                if verdict == 0 and first and point is not None and point[3] >= theta:
                    # second-order correction: re-solve with the constraint residual at
                    # the trial point, to follow the curvature of the rows
                    rp_soc = alpha * rp + (point[1] - (s + alpha * ds))
                    th_prev = theta
                    for _soc in range(_MAX_SOC):
                        d_soc = direction(mu, tau, rp_soc)
                        v_soc, p_soc = trial(d_soc[5], d_soc[0], d_soc[1], alpha)
                        if v_soc:
                            verdict, point = v_soc, p_soc
                            dx, ds, dy, dzl, dzu, _, a_z, _ = d_soc
                            alpha = d_soc[5]
                            break
                        if p_soc is None or p_soc[3] > _KAPPA_SOC * th_prev:
                            break
                        th_prev = p_soc[3]
                        rp_soc = d_soc[5] * rp_soc + (p_soc[1] - (s + d_soc[5] * d_soc[1]))
                first = False
                if verdict:
                    break
                alpha *= 0.5
            if not verdict:
                if stationary is not None and e_comp <= acc_tol and e_dual <= _P1_DUAL and \
                        abs(f - f_last) <= 1e-5 * max(1.0, abs(f)) and stationary(x):
                    return _Exit(SolveOutcome.INFEASIBLE, x, "stationary", E0)
                if E0 <= acc_tol:
                    return _Exit(SolveOutcome.OPTIMAL, x, "solved to acceptable level "
                                 "(line search)", E0)
                return _Exit(SolveOutcome.FAILURE, x, "line search failed", E0)
            if verbose:
                print(f"      alpha={alpha:.3g} a_max={a_max:.3g} a_z={a_z:.3g} "
                      f"f-type={verdict == 2}")
            if verdict == 1:
                filt.append(((1 - _GAMMA_THETA) * theta, phi - _GAMMA_PHI * theta))
            assert point is not None          # an accepted trial point has b > 0
            x, r, f, logsum, dampsum = point[0], point[1], point[2], point[4], point[5]
            K.row_accept(s, ds, alpha, y, dy, zl, dzl, zu, dzu, a_z, hasl, hasu, mu,
                         _KAPPA_SIGMA, sl, su)
            if free:
                refs.append(E0)
                if len(refs) > _KKT_RED_ITERS:
                    refs.pop(0)


def banded_solver_for(grid: Grid, eval_u: np.ndarray,
                      options: dict | None = None) -> BandedSolver:
    """A :class:`BandedSolver` for this structure (its structure is cached, see _CACHE)."""
    return BandedSolver(grid, eval_u, options)
