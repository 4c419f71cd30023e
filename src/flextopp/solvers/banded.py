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
is :mod:`flextopp.solvers.banded_nlp`.  This module is above 600 lines because of
:meth:`BandedSolver._ipm`, the filter line-search loop, one function of ~250 lines whose
steps (the barrier update, the direction, the line search with its second-order
corrections, the acceptance) share the iterate's arrays as loop variables.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import lapack

from ..core.constraints import CanonicalConstraint
from ..errors import InvalidInputError
from ..transcription.quartic import Grid
from . import _banded_kernels as K
from .base import B_MIN, LocalSolution, SolveOutcome
from .banded_nlp import ElasticNLP, Failure, Limit, MainNLP, Rows, cached_structure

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
        self._st = cached_structure(grid, self.eval_u)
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
            main = MainNLP(self._st, Rows(self._st, constraints))
            start = self._warm_rows(main, warm) if isinstance(warm, WarmStart) else None
            outcome = None
            if start is not None:
                try:
                    ex = self._ipm(main, start[0], float(self.options["tol"]), warm=start[1:])
                    outcome, c, msg = ex.outcome, ex.x, ex.message + " (warm start)"
                except Limit as lim:
                    outcome, c, msg = lim.outcome, self._last, f"{lim.outcome.value} " \
                        f"after {self._iters} iterations (warm start)"
                except Failure:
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

    def _warm_rows(self, main: MainNLP, w: WarmStart) -> tuple | None:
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
        self._last = c
        try:
            outcome, x, msg = self._attempt(main, c)
            if outcome is not SolveOutcome.FAILURE:
                return outcome, x, msg
            # phase 1 failed: a bound continuation from a constant start
            return self._continuation(main, msg)
        except Limit as lim:
            return lim.outcome, self._last, f"{lim.outcome.value} after {self._iters} " \
                "iterations"
        except Failure as f:
            return SolveOutcome.FAILURE, self._last, str(f)

    def _attempt(self, main: MainNLP, c: np.ndarray) -> tuple[SolveOutcome, np.ndarray, str]:
        """Phase 2 from c, feasible or not (IPOPT's way: the filter accepts infeasible
        iterates); when its line search fails, phase 1 decides from the start point:
        infeasible, or a feasible point to restart phase 2 from (at most 3 times).  A
        failure of the method is returned as FAILURE; limits raise Limit."""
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
        except Failure as f:
            return SolveOutcome.FAILURE, self._last, str(f)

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

    def _feasible(self, main: MainNLP, c: np.ndarray) -> tuple[bool, np.ndarray, str]:
        """Phase 1 from c: (True, a point whose rows hold to _P1_DONE, message), or (False,
        the least infeasible c found, message) when phase 1 converges with a largest
        normalised violation above _INFEASIBLE_T."""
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
        raise Failure(f"phase 1 failed: {ex.message}")

    def _tick(self) -> None:
        self._iters += 1
        if self._iters > int(self.options["max_iter"]):
            raise Limit(SolveOutcome.ITERATION_LIMIT)
        if time.perf_counter() > self._deadline:
            raise Limit(SolveOutcome.TIME_LIMIT)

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
            raise Failure("start point with b <= 0")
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
    """A :class:`BandedSolver` for this structure (its structure is cached, see STRUCTURE_CACHE)."""
    return BandedSolver(grid, eval_u, options)
