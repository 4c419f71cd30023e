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

The problem it solves (structure, rows, the main and phase-1 NLPs and their Newton systems)
is :mod:`flextopp.solvers.banded_nlp`; the method itself, as named steps on a typed
iterate, :mod:`flextopp.solvers.ipm`.  This module is the driver: the start, phase 2,
phase 1, the bound continuation and warm starts, within one budget of iterations and time
whose limits are outcomes.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.linalg import lapack

from ..core.constraints import CanonicalConstraint
from ..transcription.quartic import Grid
from . import _banded_kernels as K
from .base import B_MIN, LocalSolution, SolveOutcome
from .banded_nlp import ElasticNLP, Failure, MainNLP, Rows, cached_structure
from .ipm import LIMITS, Budget, Exit, IpmOptions, Snapshot, run_ipm

__all__ = ["BandedSolver", "DEFAULT_OPTIONS", "WarmStart", "MappedWarm", "banded_solver_for"]

#: options of :class:`BandedSolver` (all optional), the fields of
#: :class:`flextopp.solvers.ipm.IpmOptions` (their meaning there)
DEFAULT_OPTIONS: dict[str, Any] = asdict(IpmOptions())

#: phase 1 decides "infeasible" when the largest normalised violation at its converged
#: point exceeds this (rows are scaled to half-width 1, so 1e-6 is a millionth of a bound)
_INFEASIBLE_T = 1e-6
#: phase 1 hands over to phase 2 once every row holds to this normalised violation
_P1_DONE = 1e-6
#: phase 1 also decides "infeasible" at a stationary point of its own problem (scaled dual
#: error and complementarity <= the acceptable tolerance for acceptable_iter iterations)
#: where the largest normalised violation of the rows at c is clearly positive, above
#: this; the consistency of its elastic variables (its primal error) does not enter: the
#: violation is measured at c itself
#: ... or with the dual error <= P1_DUAL (flextopp.solvers.ipm) while its objective
#: changes by <= 1e-8 (of max(1, |objective|)) per iteration, or when its line search fails
#: with the dual error <= P1_DUAL and the last change <= 1e-5 (measured on the randomized
#: benchmark: near its optimum phase 1 sits at mu = mu_min with a dual error alternating
#: between 1e-3 and 1e-9, its objective fixed to 6-10 digits, and its line search fails
#: there)
_P1_CLEAR = 1e-3

#: bound continuation (when phase 1 fails): every bound is widened by t times its
#: half-width (one-sided rows: max(1, |bound|)), t starting at twice the smallest largest
#: normalised violation of a constant start (plus _HOM_PAD) and divided by _HOM_FACTOR
#: per step down to _HOM_LAST, then 0
_HOM_PAD = 1e-3
_HOM_FACTOR = 10.0
_HOM_LAST = 1e-3


@dataclass(frozen=True)
class WarmStart:
    """The final iterate of an optimal phase-2 solve, for a warm start of the same NLP with
    rows added at new evaluation points (the planner's refinement, docs/method.md §9): the
    grid and evaluation points it belongs to, the row families' signature and bounds (a
    row is carried over only where its point, family and bounds are the same), and the
    iterate's snapshot (the coefficients c, per row the slack and the multipliers, mu; the
    gaps follow from the slack)."""

    grid_u: np.ndarray
    eval_u: np.ndarray
    sq: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    iterate: Snapshot
    #: the families' keys (:attr:`Rows.keys`), None with nonlinear springs
    families: tuple | None = None


@dataclass(frozen=True)
class MappedWarm:
    """A warm start of another NLP on the same physical rows at other points: the final
    iterate ``warm`` of a plan's solve, for the remainder of that plan (a re-plan from a
    state on it, docs/method.md §12): ``point_of[e]`` is the old evaluation point of the
    new point e (-1: a new point, whose rows start as added ones), families are matched by
    their keys, the row multipliers and mu scaled by ``factor`` (the objective's scale,
    sqrt(T's unit), changes with the time scale of b); the coefficients c are those of the
    start z0 given to :meth:`BandedSolver.solve` (the old motion on the new grid)."""

    warm: WarmStart
    point_of: np.ndarray
    factor: float
    #: iterations the warm attempt may take; it ends there, or when not optimal, without
    #: the cold solve a WarmStart is followed by (its caller has a way of its own)
    max_iter: int = 40
    #: b~_new / b~_old at a point (the b floors' rows change units so: their multipliers
    #: scale by factor / b_ratio, keeping their complementarity)
    b_ratio: float = 1.0


#: a warm start begins at mu = max(_WARM_MU, the previous final mu) (free mode re-probes
#: mu at the first iteration); the carried-over rows keep their slacks and multipliers
_WARM_MU = 1e-9
#: a mapped warm start's rows at new points start this far inside their bounds
_WARM_PUSH_NEW = 1e-6

# ----------------------------------------------------------------------------- the solver
class BandedSolver:
    """The banded interior-point solver for one structure (grid, evaluation points);
    :meth:`solve` takes the numbers of the canonical constraints and a start z0
    (piecewise-quartic layout of :mod:`flextopp.transcription.quartic`)."""

    name = "banded"

    def __init__(self, grid: Grid, eval_u: np.ndarray, options: dict | None = None) -> None:
        self.options = IpmOptions.from_dict({**DEFAULT_OPTIONS, **(options or {})})
        self.grid = grid
        self.eval_u = np.asarray(eval_u, dtype=float)
        self._st = cached_structure(grid, self.eval_u)
        self._budget = Budget(self.options.max_iter, 0.0)
        #: (nlp, its final iterate) of the last converged run of the method without a
        #: stop test (phase 2 of the main NLP, or of a widened one in the continuation)
        self._final: tuple[Any, Snapshot] | None = None

    # ------------------------------------------------------------------ public
    def solve(self, constraints: list[CanonicalConstraint], z0: np.ndarray,
              warm: object | None = None) -> LocalSolution:
        """Solve from z0; the outcome, the solution in the z layout, T [s], iterations
        (Newton steps of both phases), wall time [s] and a message.  ``warm``: the
        :class:`WarmStart` of an earlier optimal solve (``LocalSolution.warm``) of this NLP
        with fewer evaluation points; its iterate is the start where it matches (same grid,
        row families and bounds at the shared points), z0 otherwise.  A warm start that
        does not end optimal (or at a limit) is followed by a cold solve from z0."""
        t0 = time.perf_counter()
        self._budget = Budget(self.options.max_iter, t0 + self.options.max_wall_time)
        self._final = None
        with K.blas_single_thread():
            main = MainNLP(self._st, Rows(self._st, constraints))
            start = (self._warm_rows(main, warm) if isinstance(warm, WarmStart) else
                     self._mapped_rows(main, warm, np.asarray(z0, dtype=float))
                     if isinstance(warm, MappedWarm) else None)
            outcome = None
            mapped = isinstance(warm, MappedWarm)
            if mapped and start is None:
                outcome, c, msg = SolveOutcome.FAILURE, self.c_of(np.asarray(z0, float)), \
                    "the warm start does not map onto this NLP"
            if start is not None:
                self._budget.last = start[0]
                if isinstance(warm, MappedWarm):
                    self._budget.max_iter = min(self._budget.max_iter, warm.max_iter)
                ex = self._ipm(main, start[0], self.options.tol, warm=start[1:])
                outcome, c, msg = ex.outcome, ex.x, ex.message + " (warm start)"
                if outcome is not SolveOutcome.OPTIMAL and outcome not in LIMITS:
                    outcome = SolveOutcome.FAILURE if mapped else None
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
            ws = WarmStart(self.grid.u, self.eval_u, rw.kinds, rw.lo, rw.hi, self._final[1],
                           rw.keys)
        return LocalSolution(outcome, z, obj, self._budget.iterations,
                             time.perf_counter() - t0, msg, self.name, ws)

    def _warm_rows(self, main: MainNLP, w: WarmStart) -> tuple | None:
        """(c, s, y, zl, zu, carried, mu) for main from w: the rows of w's points
        carried over (their slack and multipliers), ``carried`` marking them; None
        when w belongs to another grid or set of row families, or any shared row's bounds
        differ."""
        rw = main.rw
        if not (w.grid_u.shape == self.grid.u.shape and np.array_equal(w.grid_u, self.grid.u)
                and np.array_equal(w.sq, rw.kinds) and w.iterate.x.size == main.n_x):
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
        snap = w.iterate
        if old_rows.size and old_rows.max() >= snap.s.size:
            return None
        if not (np.array_equal(rw.lo[new_rows], w.lo[old_rows])
                and np.array_equal(rw.hi[new_rows], w.hi[old_rows])):
            return None
        m = rw.m
        carried = np.zeros(m, dtype=np.bool_)
        carried[new_rows] = True
        out = []
        for a in (snap.s, snap.y, snap.zl, snap.zu):
            b = np.zeros(m)
            b[new_rows] = a[old_rows]
            out.append(b)
        return (snap.x.copy(), *out, carried, max(_WARM_MU, float(snap.mu)))

    def _mapped_rows(self, main: MainNLP, mw: MappedWarm, z0: np.ndarray) -> tuple | None:
        """(c, s, y, zl, zu, carried, mu) for main from the warm start of another NLP on the
        same physical rows (:class:`MappedWarm`): c from z0, the rows of the old points
        and families with equal bounds carried (multipliers times ``factor``), the others
        starting as added rows; None when either NLP has nonlinear springs' families."""
        w, rw = mw.warm, main.rw
        if w.families is None or rw.keys is None or mw.point_of.size != rw.E:
            return None
        old_f = {k: f for f, k in enumerate(w.families)}
        f_new = np.array([f for f, k in enumerate(rw.keys) if k in old_f], dtype=np.int64)
        f_old = np.array([old_f[rw.keys[f]] for f in f_new], dtype=np.int64)
        e_new = np.flatnonzero(mw.point_of >= 0)
        e_old = mw.point_of[e_new]
        Ro, Eo = len(w.families), w.eval_u.size
        if e_new.size == 0 or (e_old.size and e_old.max() >= Eo):
            return None
        new_rows = np.concatenate([(e_new[:, None] * rw.R + f_new[None, :]).ravel(),
                                   rw.nl + e_new])
        old_rows = np.concatenate([(e_old[:, None] * Ro + f_old[None, :]).ravel(),
                                   Ro * Eo + e_old])
        same = (rw.lo[new_rows] == w.lo[old_rows]) & (rw.hi[new_rows] == w.hi[old_rows])
        new_rows, old_rows = new_rows[same], old_rows[same]
        snap = w.iterate
        carried = np.zeros(rw.m, dtype=np.bool_)
        carried[new_rows] = True
        out = [np.zeros(rw.m) for _ in range(4)]
        out[0][new_rows] = snap.s[old_rows]
        scale = np.where(new_rows >= rw.nl, mw.factor / mw.b_ratio, mw.factor)
        for a, src in zip(out[1:], (snap.y, snap.zl, snap.zu)):
            a[new_rows] = scale * src[old_rows]
        c = self.c_of(z0)
        mu = max(_WARM_MU, mw.factor * float(snap.mu))
        v = main.values(c)
        if v is None:
            return None
        self._equality_multipliers(main, c, carried, out, mu)
        # the other rows of the new points: slack at the row's value at c (pushed inside
        # its bounds as the carried ones), multipliers centred for mu (the start is the old
        # motion: these rows hold there as they did between the old points)
        rest = np.flatnonzero(~carried)
        s_, y_, zl_, zu_ = out
        s_[rest] = np.clip(v[0][rest], rw.lo[rest], rw.hi[rest])
        gap = np.minimum(_WARM_PUSH_NEW, 0.5 * (rw.hi[rest] - rw.lo[rest]))
        s_[rest] = np.clip(s_[rest], rw.lo[rest] + gap, rw.hi[rest] - gap)
        zl_[rest] = np.where(rw.hasl[rest], mu / np.maximum(s_[rest] - rw.lo[rest], 1e-300), 0.0)
        zu_[rest] = np.where(rw.hasu[rest], mu / np.maximum(rw.hi[rest] - s_[rest], 1e-300), 0.0)
        y_[rest] = zu_[rest] - zl_[rest]
        carried[rest] = True
        # (the carried slacks keep the old optimum's gaps: the start is its continuation)
        return (c, *out, carried, mu, 0.0)

    def _equality_multipliers(self, main: MainNLP, c: np.ndarray, carried: np.ndarray,
                              out: list[np.ndarray], mu: float) -> None:
        """The multipliers of the rows not carried that fix a value (a boundary state's
        rows: the cut of the old plan's motion at the state is theirs to hold) by least
        squares on the dual residual grad f + J' y of the carried ones, in place (those
        rows then count as carried, their slack at their value)."""
        rw = main.rw
        eq = np.flatnonzero(~carried & rw.hasl & rw.hasu & (rw.lo_orig == rw.hi_orig))
        v = main.values(c)
        if eq.size == 0 or v is None or eq.size > 16:
            return
        s, y, zl, zu = out
        rd, _ = main.linearize(c, y)
        A = np.empty((c.size, eq.size))
        e = np.zeros(rw.m)
        for k, i in enumerate(eq):
            e[i] = 1.0
            A[:, k] = main.jt(e)
            e[i] = 0.0
        yb = np.linalg.lstsq(A, -rd, rcond=None)[0]
        if not (np.all(np.isfinite(yb))
                and np.max(np.abs(rd + A @ yb)) < np.max(np.abs(rd))):
            return               # (no better than without: the rows start as added ones)
        # (the row's value at c, inside its relaxed band: a start fitted on a first interval
        # merged with the next, SLIVER, meets the fixed state to ~1e-6, not to the band)
        s[eq] = np.clip(v[0][eq], rw.lo[eq] + 0.25 * (rw.hi[eq] - rw.lo[eq]),
                        rw.hi[eq] - 0.25 * (rw.hi[eq] - rw.lo[eq]))
        sl, su = s[eq] - rw.lo[eq], rw.hi[eq] - s[eq]
        zu[eq] = np.maximum(yb, 0.0) + mu / np.maximum(su, 1e-300)
        zl[eq] = np.maximum(-yb, 0.0) + mu / np.maximum(sl, 1e-300)
        y[eq] = zu[eq] - zl[eq]
        carried[eq] = True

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
            raise Failure("B-spline fit failed")
        return lapack.dpbtrs(cb, rhs, lower=1)[0]

    # ------------------------------------------------------------------ driver
    def _run(self, main: MainNLP, z0: np.ndarray) -> tuple[SolveOutcome, np.ndarray, str]:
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
        self._budget.last = c
        try:
            outcome, x, msg = self._attempt(main, c)
            if outcome is not SolveOutcome.FAILURE:
                return outcome, x, msg
            # phase 1 failed: a bound continuation from a constant start
            return self._continuation(main, msg)
        except Failure as f:     # (the start's B-spline fit; phase 1's start)
            return SolveOutcome.FAILURE, self._budget.last, str(f)

    def _attempt(self, main: MainNLP, c: np.ndarray) -> tuple[SolveOutcome, np.ndarray, str]:
        """Phase 2 from c, feasible or not (IPOPT's way: the filter accepts infeasible
        iterates); when its line search fails, phase 1 decides from the start point:
        infeasible, or a feasible point to restart phase 2 from (at most 3 times).  A
        failure of the method is FAILURE, a limit its outcome (at the budget's last
        point)."""
        start = c
        try:
            for attempt in range(3):
                ex = self._ipm(main, c, self.options.tol)
                if ex.outcome is not SolveOutcome.FAILURE or \
                        ex.message != "line search failed":
                    return ex.outcome, ex.x, ex.message
                verdict, c, msg = self._feasible(main, start if attempt == 0 else ex.x)
                if verdict is not None:
                    return verdict, c, msg
            return SolveOutcome.FAILURE, c, "line search failed after 3 restarts"
        except Failure as f:     # (phase 1's start)
            return SolveOutcome.FAILURE, self._budget.last, str(f)

    def _continuation(self, main: MainNLP, why: str) -> tuple[SolveOutcome, np.ndarray, str]:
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
            return SolveOutcome.FAILURE, self._budget.last, why
        t = 2.0 * best[0] + _HOM_PAD
        x, t_ok, fails, steps = best[1], None, 0, 0
        while True:
            steps += 1
            sub = main if t == 0.0 else main.widened(t * w)
            outcome, xn, msg = self._attempt(sub, x)
            if outcome in LIMITS:
                return outcome, xn, msg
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

    def _feasible(self, main: MainNLP, c: np.ndarray
                  ) -> tuple[SolveOutcome | None, np.ndarray, str]:
        """Phase 1 from c: (None, a point whose rows hold to _P1_DONE, message), or
        (INFEASIBLE, the least infeasible c found, message) when phase 1 converges with a
        largest normalised violation above _INFEASIBLE_T; (FAILURE or a limit, the budget's
        last point, message) when phase 1 itself ends there."""
        p1 = ElasticNLP(main)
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
            raise Failure("phase 1 needs b > 0 at its start")
        nc = p1.n_c

        def worst(x: np.ndarray) -> float:
            v = main.values(x[:nc])
            return float("inf") if v is None else float(np.max(p1.violations(x[:nc], v[0]),
                                                               initial=0.0))

        ex = self._ipm(p1, x0, self.options.tol,
                       stop=lambda x, r: float(np.max(x[nc:], initial=0.0)) < _P1_DONE
                       and worst(x) < _P1_DONE,
                       stationary=lambda x: worst(x) > _P1_CLEAR)
        if ex.outcome in LIMITS or ex.failed:
            return ex.outcome, ex.x, ex.message
        c1 = ex.x[:nc]
        t = worst(ex.x)
        if ex.message == "stop" or t <= _INFEASIBLE_T:
            return None, c1, "feasible"
        if ex.message == "stationary":
            v1 = main.values(c1)
            tot = float("nan") if v1 is None else \
                float(np.sum(np.maximum(p1.violations(c1, v1[0]), 0.0)))
            return SolveOutcome.INFEASIBLE, c1, f"infeasible: phase 1 reached a stationary point with the " \
                f"largest normalised bound violation {t:.3g} (summed {tot:.3g})"
        if ex.outcome is SolveOutcome.OPTIMAL:
            return SolveOutcome.INFEASIBLE, c1, f"infeasible: phase 1 converged with the largest normalised " \
                f"bound violation {t:.3g} (summed {float(np.sum(ex.x[nc:])):.3g})"
        return SolveOutcome.FAILURE, self._budget.last, f"phase 1 failed: {ex.message}"

    def _ipm(self, nlp: Any, x: np.ndarray, tol: float, **kw: Any) -> Exit:
        """One run of the method (:func:`flextopp.solvers.ipm.run_ipm`) within this solve's
        budget; the final iterate of a converged phase-2 run is kept (``_final``)."""
        ex = run_ipm(nlp, x, tol, self.options, self._budget, **kw)
        if ex.final is not None:
            self._final = (nlp, ex.final)
        return ex


def banded_solver_for(grid: Grid, eval_u: np.ndarray,
                      options: dict | None = None) -> BandedSolver:
    """A :class:`BandedSolver` for this structure (its structure is cached, see STRUCTURE_CACHE)."""
    return BandedSolver(grid, eval_u, options)
