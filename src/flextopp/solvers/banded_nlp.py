"""The banded solver's problem (:mod:`flextopp.solvers.banded` solves it): the structure of
a grid and its evaluation points (the quartic B-spline maps to (b, a1, a2, a3) there, cached),
the scaled rows of the canonical constraints, the main NLP with its banded condensed Newton
system, and the elastic phase-1 NLP whose Newton matrix keeps the same band."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..cache import BoundedCache
from ..core.constraints import CanonicalConstraint
from ..core.elastic import SpringForm, SpringRows
from ..core.monomials import INDEX
from ..errors import InvalidInputError
from ..transcription.quartic import Grid, spline_bands, spline_maps, state_maps
from . import _banded_kernels as K
from .base import B_MIN

__all__ = ["Structure", "structure", "cached_structure", "STRUCTURE_CACHE", "Rows", "INERTIA", "INERTIA_FAILED",
           "merge_shifted", "Failure", "factor_band", "MainNLP", "ElasticNLP"]

_BOUND_RELAX = 1e-8        # rows relaxed by this fraction of max(1, |bound|), as IPOPT does
_DELTA_0 = 1e-4            # inertia correction: first shift of the diagonal (IPOPT's)
_DELTA_MIN = 1e-20
_DELTA_MAX = 1e40
_KAPPA_W_MINUS = 1.0 / 3
_KAPPA_W_PLUS = 8.0
_KAPPA_W_PLUS_FIRST = 100.0
#: the inertia correction's constants, in K.band_factor's order
INERTIA = (_DELTA_0, _DELTA_MIN, _DELTA_MAX, _KAPPA_W_MINUS, _KAPPA_W_PLUS,
           _KAPPA_W_PLUS_FIRST)
#: what a failed inertia correction says
INERTIA_FAILED = "inertia correction failed: no positive definite shift found"
#: phase 1 starts every relaxed row this far inside its relaxed bound
_P1_PUSH = 1e-2


@dataclass(frozen=True)
class Structure:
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


def _point_blocks(grid: Grid, x: np.ndarray, dmax: int) -> tuple[np.ndarray, np.ndarray]:
    """(interval of each point, its (len(x), dmax + 1, 5) block): the B-spline bands of
    :func:`spline_bands`, whose first coefficient is the point's interval index."""
    j, _ = grid.locate(x)
    first, bands = spline_bands(grid.u, x, dmax)
    # (a point's B-spline span is its interval on a strictly increasing grid)
    assert np.array_equal(first, j), "B-spline spans differ from the grid's intervals"
    return j, bands.transpose(1, 0, 2)


def structure(grid: Grid, eval_u: np.ndarray) -> Structure:
    u = grid.u
    n = grid.N + 4
    je, SE = _point_blocks(grid, eval_u, 3)
    ug, wg = grid.gauss()
    jg, SG3 = _point_blocks(grid, ug, 0)
    SG = SG3[:, 0, :]
    nodes = spline_maps(u, u, 3)
    w = spline_maps(u, grid.midpoints(), 4)[4]
    return Structure(n=n, colE=je.astype(np.int64), SE=np.ascontiguousarray(SE),
                      colG=jg.astype(np.int64), SG=np.ascontiguousarray(SG),
                      wG=np.ascontiguousarray(wg), node_maps=tuple(nodes) + (w,),
                      fitG=state_maps(grid, ug)[0].tocsr())


#: structures by (grid nodes, evaluation points); bounded: at most STRUCTURE_CACHE_MAX entries, the
#: least recently used one is dropped (a plan() uses 1 + its refinements)
STRUCTURE_CACHE_MAX = 16
STRUCTURE_CACHE: BoundedCache[bytes, Structure] = BoundedCache(STRUCTURE_CACHE_MAX)


def cached_structure(grid: Grid, eval_u: np.ndarray) -> Structure:
    key = grid.u.tobytes() + b"|" + np.asarray(eval_u, float).tobytes()
    return STRUCTURE_CACHE.get_or_create(key, lambda: structure(grid, np.asarray(eval_u, float)))


class Rows:
    """The numbers of one solve: R row families (constraint, joint) at the E evaluation
    points, then b >= B_MIN at the E evaluation and G Gauss points.  Flat row order:
    point-major (row e * R + f), then the E, then the G b-rows."""

    def __init__(self, st: Structure, constraints: list[CanonicalConstraint]) -> None:
        E = st.colE.size
        C, sq, lo, hi = [], [], [], []
        keys: list[tuple[str, str | None, int]] = []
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
                sq.append(bool(c.form.sqrt_b)); keys.append((c.key, c.boundary, i))
        if len(spring) > 1:
            spring, slo, shi = merge_shifted(spring, slo, shi)
        #: the rows of nonlinear springs (families after the linear ones at every point),
        #: or None: a robot with linear springs is solved exactly as before
        self.spring = SpringRows(spring) if spring else None
        self.R_lin = len(C)
        #: each family's bound, boundary label and column (a warm start on another set of
        #: points maps its rows by these); None with nonlinear springs' families
        self.keys: tuple[tuple[str, str | None, int], ...] | None = \
            None if spring else tuple(keys)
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


def merge_shifted(spring: list[tuple[SpringForm, int]], lo: list[np.ndarray],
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
class Failure(Exception):
    """The method cannot continue (no positive definite shift was found)."""


def factor_band(ab: np.ndarray, delta_last: float) -> tuple[np.ndarray, float]:
    """Banded Cholesky factor of ab + delta I for the smallest delta of IPOPT's
    inertia-correction sequence that succeeds: 0 first, then delta_0 (or a third of the last
    nonzero delta), growing 100x the first time and 8x after.  A failed factorisation means
    the condensed matrix is not positive definite, i.e. the KKT matrix has the wrong
    inertia.  (A shift relative to the diagonal was tried: the diagonal of J' Sigma J
    reaches 1e10 near the solution, and the relative shift stalled phase 1.)  The
    factorisation is LAPACK's unblocked dpbtf2 written out in a kernel
    (K.band_factor): the whole shift sequence is one call."""
    cb, delta, ok = K.band_factor(ab, delta_last, *INERTIA)
    if not ok:
        raise Failure(INERTIA_FAILED)
    return cb, float(delta)


class MainNLP:
    """min T(c) s.t. lo <= row(c) <= hi: the planning NLP in the B-spline coefficients."""

    def __init__(self, st: Structure, rw: Rows) -> None:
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

    def compiled_rows(self) -> tuple | None:
        """The structure's and the rows' arrays of K.main_iteration (the method's iteration
        as one compiled call, flextopp.solvers.ipm), with the spring rows' (``sp`` of the
        kernels' section on them); None when a spring law has no closed form there (a
        polynomial or tabulated spring: NumPy's Newton inverses, the Python loop)."""
        st, rw = self.st, self.rw
        sr = rw.spring
        sp: tuple | None = None
        if sr is None:
            pass
        elif sr.compiled is None:
            return None
        else:
            laws = sr.compiled.laws
            c = np.ascontiguousarray
            sp = (c(sr.C, dtype=float), c(sr.sq, dtype=np.bool_), c(sr.idx, dtype=np.int64),
                  c(sr.weights, dtype=float), c(laws.slot, dtype=np.int64),
                  c(laws.law, dtype=np.int64), c(laws.par, dtype=float),
                  c(laws.fam_pair, dtype=np.int64), c(laws.zcode, dtype=np.int64),
                  c(laws.zpar, dtype=float), c(rw.lin_rows, dtype=np.int64),
                  c(rw.spring_rows, dtype=np.int64), c(rw.spring_free, dtype=np.bool_),
                  bool(rw.any_free))
        return (st.colE, st.SE, st.colG, st.SG, st.wG, rw.C, rw.sq, st.n, rw.E, rw.m, sp,
                self.hasl, self.hasu, self.onlyl, self.onlyu)

    def point_data(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The point states and b at the Gauss points at x: those of the last values() call
        when it was at x (as linearize() reuses them)."""
        lx, lv, X, bg = self._last_values
        if not (lx is x and lv is not None):
            if self.values(x) is None:  # pragma: no cover - iterates have b > 0
                raise Failure("linearisation at a point with b <= 0")
            lx, lv, X, bg = self._last_values
        return X, bg

    def widths(self) -> np.ndarray:
        """Per constraint row (not the b floors): the unit of the bound continuation, the
        half-width of a two-sided row (1 after the scaling), max(1, |bound|) otherwise."""
        rw = self.rw
        lo, hi = rw.lo_orig[: rw.nl], rw.hi_orig[: rw.nl]
        w = hi - lo
        one = np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi),
                                                                             hi, 0.0))))
        return np.where(np.isfinite(w) & (w > 0), 0.5 * np.where(np.isfinite(w), w, 0.0), one)

    def widened(self, d: np.ndarray) -> "MainNLP":
        """The same NLP with every constraint row's finite bounds moved outwards by d."""
        rw = copy.copy(self.rw)
        nl = rw.nl
        for name, sign in (("lo", -1.0), ("hi", 1.0), ("lo_orig", -1.0), ("hi_orig", 1.0)):
            a = getattr(self.rw, name).copy()
            a[:nl] = a[:nl] + sign * d
            setattr(rw, name, a)
        return MainNLP(self.st, rw)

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
                raise Failure("linearisation at a point with b <= 0")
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
        h, z = sr.jets(iv)
        _, g, iG, iH, coef = K.spring_parts(sr.C, sr.sq, sr.idx, sr.weights, h, z, self.X)
        if rw.any_free:
            free = rw.spring_free
            g = np.where(free[:, :, None], 0.0, g)
        self.spring_parts = (iG, iH, coef)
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
        if rw.any_free:             # (a free row is no row: its Hessian counts nowhere)
            ys = np.where(rw.spring_free, 0.0, ys)
        A = K.spring_blocks(ys, ss, rw.spring.idx, self.spring_grad, *self.spring_parts)
        return K.add_point_blocks(st.colE, st.SE, A, ab)

    def factor(self, y: np.ndarray, sig: np.ndarray) -> float:
        self._cb, self._delta = factor_band(self.band(y, sig), self._delta_last)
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


class ElasticNLP:
    """Phase 1: min sum_k v_k over x = (c, v) s.t. sigma_k (row(c) - bound_k) + v_k >= 0
    and v_k >= 0 for every finite bound k of every constraint row (a two-sided row gives
    two), and b(c) >= B_MIN (not relaxed): the summed normalised violation (rows are
    scaled to half-width 1), as in IPOPT's restoration phase.  Each v_k appears in its own
    two rows only, so it is eliminated row by row: the Newton matrix stays the banded
    c-block, with the row weight Sigma_r Sigma_v / (Sigma_r + Sigma_v)."""

    def __init__(self, main: MainNLP) -> None:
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
        self._cb, self._delta = factor_band(self.main.band(ym, sm, with_objective=False),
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


