"""IPOPT's primal-dual filter line-search interior-point method (Waechter & Biegler 2006)
as named steps, for an NLP min f(x) s.t. lo <= row(x) <= hi with a slack on every row
whose Newton matrix W + J' Sigma J the NLP itself factors (:class:`MainNLP` and
:class:`ElasticNLP` of :mod:`flextopp.solvers.banded_nlp`: banded, O(N)).

One iteration of :func:`run_ipm`:

1. :func:`kkt_errors` of the iterate (scaled dual, primal and complementarity errors), the
   convergence and phase 1's stationarity tests (:class:`_Watch`);
2. :func:`update_barrier`: mu in free mode (Mehrotra's probe, :func:`probe_mu`) unless the
   KKT error stalls, then the monotone Fiacco-McCormick rule;
3. the factorisation of the Newton matrix and the :func:`direction` (the free mode's from
   the probe's two parts, the Newton step being affine in mu);
4. :func:`filter_line_search` on (theta, barrier function phi), with the
   :func:`second_order_correction` at the first trial step;
5. :func:`accept` the trial point and the multipliers' step.

The iterate is a :class:`Iterate`; an optimal exit carries a :class:`Snapshot` of it (a
warm start of a later solve); the iteration and time limits are outcomes of
:class:`Exit`, as is a failure of the method (no positive definite shift of the Newton
matrix), never exceptions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields
from typing import Any, Callable

import numpy as np

from ..errors import InvalidInputError
from . import _banded_kernels as K
from .base import SolveOutcome
from .banded_nlp import INERTIA, INERTIA_FAILED, Failure

__all__ = ["IpmOptions", "Iterate", "Snapshot", "Exit", "Budget", "run_ipm", "LIMITS"]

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
#: phase 1's stationarity: the dual error at most this with the objective fixed to 1e-8
#: (the measurement behind it: :mod:`flextopp.solvers.banded`, _P1_DUAL)
P1_DUAL = 1e-3

#: a warm start's added rows start with multipliers centred for this mu, z = mu / gap
#: (why this value, measured: docs/method.md §9)
WARM_NEW_MU = 3e-5
#: the slacks of a warm start's carried rows start at least this far (scaled rows: bound
#: half-width 1) inside their bounds (why this value, measured: docs/method.md §9)
WARM_PUSH = 1e-3

#: the outcomes of a solve that ran out of its budget
LIMITS = (SolveOutcome.TIME_LIMIT, SolveOutcome.ITERATION_LIMIT)


@dataclass(frozen=True)
class IpmOptions:
    """The method's options.  ``tol``: scaled KKT error at which the solve ends (IPOPT's
    tol; the barrier leaves a bias in T of the order of tol, so 1e-9 keeps T within ~1e-7 of
    the exact local optimum); ``acceptable_tol`` and ``acceptable_iter``: a point whose
    error stays below acceptable_tol for that many consecutive iterations is accepted;
    ``max_iter``: Newton iterations of a whole solve (every phase; 2000: the bound
    continuation of benchmark case 204 took 667, 1279 with a smaller step);
    ``max_wall_time``: s of wall time; ``mu_init``: first barrier parameter; ``verbose``:
    print one line per iteration."""

    tol: float = 1e-9
    acceptable_tol: float = 1e-7
    acceptable_iter: int = 3
    max_iter: int = 2000
    max_wall_time: float = 1e20
    mu_init: float = 0.1
    verbose: bool = False

    @classmethod
    def from_dict(cls, options: dict[str, Any]) -> "IpmOptions":
        """The record of a dict of options (a typed error names unknown keys)."""
        known = {f.name: f.type for f in fields(cls)}
        unknown = set(options) - set(known)
        if unknown:
            # (no case-file key or PlanOptions field reaches these: plan.ipopt goes to IPOPT,
            # which plan.solver = "ipopt" uses throughout)
            raise InvalidInputError("options", f"unknown banded-solver option(s) "
                                    f"{sorted(unknown)}; known: {sorted(known)}",
                                    value=dict(options))
        cast = {"float": float, "int": int, "bool": bool}
        return cls(**{k: cast[str(known[k])](v) for k, v in options.items()})


class Budget:
    """The iterations and wall time of one solve, shared by its phases; ``last``: the
    coefficients c of the iterate that began the last iteration (what a limit returns)."""

    def __init__(self, max_iter: int, deadline: float) -> None:
        self.iterations = 0
        self.max_iter = max_iter
        self.deadline = deadline
        self.last = np.empty(0)

    def tick(self) -> SolveOutcome | None:
        """Count an iteration; the limit it reaches, if any."""
        self.iterations += 1
        if self.iterations > self.max_iter:
            return SolveOutcome.ITERATION_LIMIT
        if time.perf_counter() > self.deadline:
            return SolveOutcome.TIME_LIMIT
        return None


@dataclass(frozen=True)
class Snapshot:
    """An iterate frozen (copies): the unknowns, per row the slack and the multipliers,
    and mu; what a warm start begins from."""

    x: np.ndarray
    s: np.ndarray
    y: np.ndarray
    zl: np.ndarray
    zu: np.ndarray
    mu: float


@dataclass
class Iterate:
    """The primal-dual iterate: x, its rows r and objective f, the slacks s with their gaps
    to the bounds (sl, su), the row multipliers y and the bound multipliers (zl, zu), the
    barrier terms of phi at s (sum of log gaps, damping sum).  :func:`accept` updates the
    arrays of s, sl, su, y, zl, zu in place."""

    x: np.ndarray
    r: np.ndarray
    f: float
    s: np.ndarray
    sl: np.ndarray
    su: np.ndarray
    y: np.ndarray
    zl: np.ndarray
    zu: np.ndarray
    logsum: float
    dampsum: float

    def snapshot(self, mu: float) -> Snapshot:
        return Snapshot(self.x.copy(), self.s.copy(), self.y.copy(), self.zl.copy(),
                        self.zu.copy(), mu)


@dataclass
class Exit:
    """How :func:`run_ipm` ended: the outcome, the point (for a limit or a failure of the
    method: :attr:`Budget.last`), a message ("optimal", "stop", "stationary", "line search
    failed", ...), the KKT error, whether the method itself failed, and the final iterate
    of a converged solve."""

    outcome: SolveOutcome
    x: np.ndarray
    message: str
    kkt: float = float("nan")
    failed: bool = False
    final: Snapshot | None = None


@dataclass
class Barrier:
    """The barrier parameter and its mode (free: Mehrotra's probe; monotone:
    Fiacco-McCormick), with the filter, which every change of mu resets."""

    mu: float
    mu_min: float
    theta_max: float
    theta_min: float
    mu_max: float = -1.0
    free: bool = True
    refs: list[float] = field(default_factory=list)   # KKT errors of the last iterates
    kkt_switch: float = np.inf                         # the KKT error at the switch
    filter: list[tuple[float, float]] = field(default_factory=list)

    def reset_filter(self) -> None:
        self.filter = [(self.theta_max, -np.inf)]


@dataclass(frozen=True)
class KKT:
    """The scaled optimality errors of an iterate (IPOPT's), the constraint violation theta,
    the average complementarity and the complementarity's scaling."""

    dual: float
    primal: float
    comp: float
    total: float
    theta: float
    avg: float
    sc: float


@dataclass
class _Watch:
    """The termination counters: iterations in a row at the acceptable level, and phase
    1's stationarity (in a row near it, the objective of the last two iterations)."""

    acc_count: int = 0
    stat_count: int = 0
    f_prev: float = np.inf
    f_last: float = np.inf


@dataclass(frozen=True)
class Linear:
    """The iteration's linearisation: objective gradient, row residual rp = r - s, the
    condensed diagonal Sigma with the inverse gaps, fraction-to-boundary tau."""

    gf: np.ndarray
    rp: np.ndarray
    sig: np.ndarray
    il: np.ndarray
    iu: np.ndarray


@dataclass
class Step:
    """A search direction: dx, ds, dy, dzl, dzu, the largest primal step a_max and the dual
    one a_z (fraction to the boundary), gbar: the barrier terms' part of phi'(0)."""

    dx: np.ndarray
    ds: np.ndarray
    dy: np.ndarray
    dzl: np.ndarray
    dzu: np.ndarray
    a_max: float
    a_z: float
    gbar: float


@dataclass(frozen=True)
class Trial:
    """A trial point x + alpha dx with its rows, objective, theta and barrier terms."""

    x: np.ndarray
    r: np.ndarray
    f: float
    theta: float
    logsum: float
    dampsum: float


# ----------------------------------------------------------------------------- the start
def start_iterate(nlp: Any, x: np.ndarray, mu: float, warm: tuple | None = None
                  ) -> tuple[Iterate, float]:
    """The first iterate from x and the first mu: slacks at the row values pushed inside
    their bounds (IPOPT's bound_push and bound_frac; the exact (linear) rows keep s = row
    value), multipliers 1 (IPOPT's bound_mult_init_val) or on the central path of mu
    (``nlp.centred_start``, phase 1: thousands of rows against one objective gradient, so
    z = 1 would swamp it); ``warm``: (s, y, zl, zu, carried, mu[, push]), see
    :func:`_warm_into`."""
    hasl, hasu, lo, hi = nlp.hasl, nlp.hasu, nlp.lo, nlp.hi
    v = nlp.values(x)
    if v is None:  # pragma: no cover - callers pass points with b > 0
        raise Failure("start point with b <= 0")
    r, f = v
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
    _, _, logsum, dampsum = K.row_trial(r, s, np.zeros(nlp.m), 0.0, sl, su, hasl, hasu,
                                        nlp.onlyl, nlp.onlyu)
    if nlp.centred_start:
        zl = np.where(hasl, mu / sl, 0.0)
        zu = np.where(hasu, mu / su, 0.0)
    else:
        zl = np.where(hasl, 1.0, 0.0)
        zu = np.where(hasu, 1.0, 0.0)
    it = Iterate(x, r, f, s, sl, su, zu - zl, zl, zu, logsum, dampsum)
    if warm is None:
        return it, mu
    return _warm_into(nlp, it, lo0, hi0, width, warm)


def _warm_into(nlp: Any, it: Iterate, lo0: np.ndarray, hi0: np.ndarray, width: np.ndarray,
               warm: tuple) -> tuple[Iterate, float]:
    """The start of a warm solve: the carried rows (``carried``) from the snapshot's slacks
    and multipliers, their slacks pushed WARM_PUSH inside their bounds (at the previous
    optimum the active rows' gaps are ~1e-10, and the step that meets the added rows moves
    them by more, so the fraction-to-boundary rule cut the first steps to alpha ~ 1e-4);
    the added rows with multipliers centred for WARM_NEW_MU (not z = 1: a one-sided row
    then starts with y = -+1 and a complementarity of its whole gap, and the step lengths
    stayed near 0 for 20 iterations on panda-sea ED); mu the snapshot's.  ``warm``: (s, y,
    zl, zu, carried, mu[, push]), push replacing WARM_PUSH (a start that is the old
    optimum's own continuation keeps its gaps: 0)."""
    hasl, hasu = nlp.hasl, nlp.hasu
    ws, wy, wzl, wzu, carried, mu = warm[:6]
    push = WARM_PUSH if len(warm) < 7 else float(warm[6])
    sl, su = it.sl, it.su
    keep = carried & ~nlp.exact   # the exact rows keep s = row value
    s = np.where(keep, ws, it.s)
    zl = np.where(keep, wzl, np.where(hasl, WARM_NEW_MU / sl, 0.0))
    zu = np.where(keep, wzu, np.where(hasu, WARM_NEW_MU / su, 0.0))
    y = np.where(keep, wy, zu - zl)
    keep_b = carried & nlp.exact  # ... but their multipliers are carried over
    y = np.where(keep_b, wy, y)
    zl = np.where(keep_b, wzl, zl)
    gap = np.minimum(push, 0.5 * width)
    s = np.where(keep, np.minimum(np.maximum(s, np.where(hasl, lo0 + gap, -np.inf)),
                                  np.where(hasu, hi0 - gap, np.inf)), s)
    sl = np.where(hasl, s - lo0, 1.0)
    su = np.where(hasu, hi0 - s, 1.0)
    _, _, logsum, dampsum = K.row_trial(it.r, s, np.zeros(nlp.m), 0.0, sl, su, hasl, hasu,
                                        nlp.onlyl, nlp.onlyu)
    return Iterate(it.x, it.r, it.f, s, sl, su, y, zl, zu, logsum, dampsum), mu


# ----------------------------------------------------------------------------- the steps
def kkt_errors(nlp: Any, it: Iterate, mu: float, rd_max: float) -> KKT:
    """IPOPT's scaled optimality errors of the iterate (the dual and complementarity errors
    divided by the multipliers' size above _S_MAX)."""
    sy, sz, mrs, e_prim, theta, mc, scm, _, nb = K.row_stats(
        it.y, it.zl, it.zu, it.sl, it.su, it.r, it.s, nlp.hasl, nlp.hasu, mu)
    avg = scm / max(1, nb)
    sd = max(_S_MAX, (sy + sz) / max(1, nlp.m + nb)) / _S_MAX
    sc = max(_S_MAX, sz / max(1, nb)) / _S_MAX
    e_dual = max(rd_max, mrs) / sd
    e_comp = mc / sc
    return KKT(e_dual, e_prim, e_comp, max(e_dual, e_prim, e_comp), theta, avg, sc)


def update_barrier(nlp: Any, it: Iterate, bar: Barrier, err: KKT, acc_tol: float) -> None:
    """The mode of mu: free mode ends when the KKT error has not dropped by _KKT_RED_FACT
    against any of the last _KKT_RED_ITERS iterates (monotone from _MONO_INIT times the
    average complementarity), and returns once it has against the error at the switch
    (below acceptable_tol the monotone mode finishes: a new probe there raised the dual
    error from 1e-9 to 4e-5 on qb-2dof ED and took 3 more iterations).  In monotone mode
    mu decreases while the barrier problem is solved to _KAPPA_EPS mu."""
    if bar.mu_max < 0:
        bar.mu_max = 1e3 * max(err.avg, bar.mu)
    E0 = err.total
    if bar.free:
        if len(bar.refs) >= _KKT_RED_ITERS and \
                not any(E0 <= _KKT_RED_FACT * q for q in bar.refs):
            bar.free = False
            bar.kkt_switch = E0
            bar.mu = float(min(max(_MONO_INIT * err.avg, bar.mu_min), bar.mu_max))
            bar.reset_filter()
    elif E0 <= _KKT_RED_FACT * bar.kkt_switch and bar.mu <= _KAPPA_EPS * err.avg and \
            E0 > acc_tol:
        bar.free = True
        bar.refs = []
    if not bar.free:
        while bar.mu > bar.mu_min:
            mcm = K.row_stats(it.y, it.zl, it.zu, it.sl, it.su, it.r, it.s, nlp.hasl,
                              nlp.hasu, bar.mu)[7]
            if max(err.dual, err.primal, mcm / err.sc) > _KAPPA_EPS * bar.mu:
                break
            bar.mu = max(bar.mu_min, min(_KAPPA_MU * bar.mu, bar.mu ** _THETA_MU))
            bar.reset_filter()


def direction(nlp: Any, it: Iterate, lin: Linear, mu: float, tau: float,
              rp: np.ndarray) -> Step:
    """The Newton step for mu with the row residual rp (the factor of the iteration's
    Newton matrix), recovered row by row."""
    dx, jdc = nlp.newton(lin.gf, lin.sig, rp, lin.il, lin.iu, mu, _KAPPA_D)
    return Step(dx, *K.row_recover(jdc, rp, lin.sig, it.y, it.sl, it.su, lin.il, lin.iu,
                                   it.zl, it.zu, nlp.hasl, nlp.hasu, nlp.onlyl, nlp.onlyu,
                                   mu, _KAPPA_D, tau))


def probe_mu(nlp: Any, it: Iterate, lin: Linear, bar: Barrier, err: KKT) -> tuple:
    """Mehrotra's probe: the affine-scaling step predicts the complementarity mu_aff, sigma
    = (mu_aff / avg)^3; mu is kept above _MU_SAFE min(avg, KKT error) so that it does not
    collapse while the dual infeasibility is still large.  Sets bar.mu (a change resets the
    filter); returns the probe's two parts of the step (affine in mu)."""
    pair = nlp.newton_pair(lin.gf, lin.sig, lin.rp, lin.il, lin.iu, _KAPPA_D)
    mu_aff = K.affine_mu(pair[2], lin.rp, it.sl, it.su, lin.il, lin.iu, it.zl, it.zu,
                         nlp.hasl, nlp.hasu)
    avg = err.avg
    sigma = min(_SIGMA_MAX, (max(mu_aff, 0.0) / avg) ** 3) if avg > 0 else 0.0
    mu_new = max(sigma * avg, _MU_SAFE * min(avg, err.total))
    mu_new = float(min(max(mu_new, bar.mu_min), bar.mu_max))
    if mu_new != bar.mu:
        bar.reset_filter()
    bar.mu = mu_new
    return pair


def _free_step(nlp: Any, it: Iterate, lin: Linear, pair: tuple, mu: float, tau: float
               ) -> Step:
    """The step for the chosen mu from the probe's two parts."""
    dx = K.combine(pair[0], pair[1], mu)
    return Step(dx, *K.row_recover(K.combine(pair[2], pair[3], mu), lin.rp, lin.sig, it.y,
                                   it.sl, it.su, lin.il, lin.iu, it.zl, it.zu, nlp.hasl,
                                   nlp.hasu, nlp.onlyl, nlp.onlyu, mu, _KAPPA_D, tau))


@dataclass(frozen=True)
class _Search:
    """What a line search's trials compare with: the iterate's theta, phi and phi'(0)."""

    theta: float
    phi: float
    gphi_d: float


def trial(nlp: Any, it: Iterate, bar: Barrier, sr: _Search, alpha: float, dx: np.ndarray,
          ds: np.ndarray, alpha_ref: float) -> tuple[int, Trial | None]:
    """The trial point x + alpha dx: 0 rejected, 1 accepted by the filter, 2 accepted by
    Armijo (f-type); and the point where b > 0 (None elsewhere)."""
    xt = it.x + alpha * dx
    vt = nlp.values(xt)
    if vt is None:
        return 0, None
    rt, ft = vt
    ok, tht, lg, dp = K.row_trial(rt, it.s, ds, alpha, it.sl, it.su, nlp.hasl, nlp.hasu,
                                  nlp.onlyl, nlp.onlyu)
    pht = ft - bar.mu * lg + _KAPPA_D * bar.mu * dp
    point = Trial(xt, rt, ft, tht, lg, dp)
    theta, gphi_d = sr.theta, sr.gphi_d
    if not (ok and np.isfinite(pht) and tht <= bar.theta_max) or \
            not all(tht < tf or pht < pf for tf, pf in bar.filter):
        return 0, point
    if theta <= bar.theta_min and gphi_d < 0 and \
            alpha_ref * (-gphi_d) ** _S_PHI > _DELTA_SW * theta ** _S_THETA:
        return (2 if pht <= sr.phi + _ETA_PHI * alpha_ref * gphi_d else 0), point
    if tht <= (1 - _GAMMA_THETA) * theta or pht <= sr.phi - _GAMMA_PHI * theta:
        return 1, point
    return 0, point


def second_order_correction(nlp: Any, it: Iterate, lin: Linear, bar: Barrier, sr: _Search,
                            tau: float, alpha: float, step: Step, point: Trial
                            ) -> tuple[int, Trial | None, Step | None]:
    """Re-solve with the constraint residual at the rejected trial point (to follow the
    curvature of the rows), at most _MAX_SOC times while theta drops by _KAPPA_SOC: the
    verdict, the point and the corrected step (taken with its own a_max) when accepted."""
    rp_soc = alpha * lin.rp + (point.r - (it.s + alpha * step.ds))
    th_prev = sr.theta
    for _ in range(_MAX_SOC):
        d = direction(nlp, it, lin, bar.mu, tau, rp_soc)
        v, p = trial(nlp, it, bar, sr, d.a_max, d.dx, d.ds, alpha)
        if v:
            return v, p, d
        if p is None or p.theta > _KAPPA_SOC * th_prev:
            break
        th_prev = p.theta
        rp_soc = d.a_max * rp_soc + (p.r - (it.s + d.a_max * d.ds))
    return 0, None, None


def filter_line_search(nlp: Any, it: Iterate, lin: Linear, bar: Barrier, err: KKT,
                       tau: float, step: Step) -> tuple[int, Trial | None, Step, float]:
    """Backtracking from a_max by halves down to alpha_min on (theta, phi), with the
    second-order correction at the first trial: the verdict (0: failed), the accepted
    point, the step taken and its length alpha."""
    mu, theta = bar.mu, err.theta
    phi = it.f - mu * it.logsum + _KAPPA_D * mu * it.dampsum
    gphi_d = float(lin.gf @ step.dx) + step.gbar
    sr = _Search(theta, phi, gphi_d)
    a_min = _GAMMA_THETA
    if gphi_d < 0:
        a_min = min(a_min, _GAMMA_PHI * theta / -gphi_d)
        if theta <= bar.theta_min:
            a_min = min(a_min, _DELTA_SW * theta ** _S_THETA / (-gphi_d) ** _S_PHI)
    a_min *= _GAMMA_ALPHA
    alpha = step.a_max
    verdict, point = 0, None
    first = True
    while alpha >= a_min:
        verdict, point = trial(nlp, it, bar, sr, alpha, step.dx, step.ds, alpha)
        if verdict == 0 and first and point is not None and point.theta >= theta:
            v, p, d = second_order_correction(nlp, it, lin, bar, sr, tau, alpha, step, point)
            if v and d is not None:
                verdict, point, step, alpha = v, p, d, d.a_max
        first = False
        if verdict:
            break
        alpha *= 0.5
    if verdict == 1:
        bar.filter.append(((1 - _GAMMA_THETA) * theta, phi - _GAMMA_PHI * theta))
    return verdict, point, step, alpha


def accept(nlp: Any, it: Iterate, point: Trial, step: Step, alpha: float, mu: float
           ) -> None:
    """Move to the trial point: x, rows and objective from it, s and the gaps with alpha,
    y with alpha, z with a_z kept within [mu / (k gap), k mu / gap] (IPOPT's
    kappa_Sigma safeguard), in place."""
    it.x, it.r, it.f, it.logsum, it.dampsum = point.x, point.r, point.f, point.logsum, \
        point.dampsum
    K.row_accept(it.s, step.ds, alpha, it.y, step.dy, it.zl, step.dzl, it.zu, step.dzu,
                 step.a_z, nlp.hasl, nlp.hasu, mu, _KAPPA_SIGMA, it.sl, it.su)


def _stationary_now(w: _Watch, err: KKT, f: float, acc_tol: float, n_acc: int) -> bool:
    """Phase 1's test, asked when the complementarity has stayed <= acceptable_tol and the
    dual error <= acceptable_tol (or <= P1_DUAL with the objective fixed to 1e-8) for
    acceptable_iter iterations."""
    flat = abs(f - w.f_prev) <= 1e-8 * max(1.0, abs(f))
    near = err.comp <= acc_tol and (err.dual <= acc_tol or (err.dual <= P1_DUAL and flat))
    w.stat_count = w.stat_count + 1 if near else 0
    w.f_last, w.f_prev = w.f_prev, f
    return w.stat_count >= n_acc


def _line_search_exit(it: Iterate, w: _Watch, err: KKT, acc_tol: float,
                      stationary: Callable[[np.ndarray], bool] | None) -> Exit:
    """A failed line search: phase 1 stationary (complementarity <= acceptable_tol, dual
    error <= P1_DUAL, the objective's last change <= 1e-5), acceptable, or a failure."""
    f = it.f
    if stationary is not None and err.comp <= acc_tol and err.dual <= P1_DUAL and \
            abs(f - w.f_last) <= 1e-5 * max(1.0, abs(f)) and stationary(it.x):
        return Exit(SolveOutcome.INFEASIBLE, it.x, "stationary", err.total)
    if err.total <= acc_tol:
        return Exit(SolveOutcome.OPTIMAL, it.x, "solved to acceptable level (line search)",
                    err.total)
    return Exit(SolveOutcome.FAILURE, it.x, "line search failed", err.total)


# ----------------------------------------------------------------------------- the loop
def run_ipm(nlp: Any, x: np.ndarray, tol: float, options: IpmOptions, budget: Budget,
            stop: Callable[[np.ndarray, np.ndarray], bool] | None = None,
            stationary: Callable[[np.ndarray], bool] | None = None,
            warm: tuple | None = None) -> Exit:
    """The method on ``nlp`` from x to the scaled KKT error ``tol`` (or acceptable_tol for
    acceptable_iter iterations).  ``stop(x, r)``: end with message "stop" when true;
    ``stationary(x)``: phase 1's infeasibility test (see :func:`_stationary_now` and
    :func:`_line_search_exit`), ending with message "stationary"; ``warm``: (s, y, zl,
    zu, carried, mu), the carried rows starting from those values.  A failure of the method
    (no positive definite shift, a linearisation at b <= 0) is an Exit with ``failed``."""
    try:
        return _loop(nlp, x, tol, options, budget, stop, stationary, warm)
    except Failure as exc:
        return Exit(SolveOutcome.FAILURE, budget.last if budget.last.size else x, str(exc),
                    failed=True)


def _loop(nlp: Any, x: np.ndarray, tol: float, o: IpmOptions, budget: Budget,
          stop: Callable[[np.ndarray, np.ndarray], bool] | None,
          stationary: Callable[[np.ndarray], bool] | None, warm: tuple | None) -> Exit:
    mu0 = o.mu_init if nlp.mu_init is None else float(nlp.mu_init)
    it, mu = start_iterate(nlp, x, mu0, warm)
    theta0 = float(np.sum(np.abs(it.r - it.s)))
    bar = Barrier(mu, tol / 100.0, 1e4 * max(1.0, theta0), 1e-4 * max(1.0, theta0))
    bar.reset_filter()
    rows = None if (stop is not None or stationary is not None) else \
        getattr(nlp, "compiled_rows", lambda: None)()
    if rows is not None:
        return _compiled_loop(nlp, rows, it, bar, tol, o, budget)
    w = _Watch()
    while True:
        if stop is not None and stop(it.x, it.r):
            return Exit(SolveOutcome.OPTIMAL, it.x, "stop")
        limit = budget.tick()
        if limit is not None:
            return Exit(limit, budget.last, f"{limit.value} after {budget.iterations} "
                        "iterations")
        budget.last = nlp.c_of(it.x)
        _, rd_max = nlp.linearize(it.x, it.y)
        lin_gf, rp = nlp.gf, it.r - it.s
        err = kkt_errors(nlp, it, bar.mu, rd_max)
        if o.verbose:
            print(f"{budget.iterations:4d} f={it.f:.10f} pr={err.primal:.2e} "
                  f"du={err.dual:.2e} co={err.comp:.2e} mu={bar.mu:.2e} "
                  f"{'free' if bar.free else 'mono'} d={nlp._delta:.1e}")
        w.acc_count = w.acc_count + 1 if err.total <= o.acceptable_tol else 0
        if err.total <= tol or w.acc_count >= o.acceptable_iter:
            return Exit(SolveOutcome.OPTIMAL, it.x, "optimal" if err.total <= tol else
                        "solved to acceptable level", err.total,
                        final=None if stop is not None else it.snapshot(bar.mu))
        if stationary is not None and \
                _stationary_now(w, err, it.f, o.acceptable_tol, o.acceptable_iter) and \
                stationary(it.x):
            return Exit(SolveOutcome.INFEASIBLE, it.x, "stationary", err.total)
        update_barrier(nlp, it, bar, err, o.acceptable_tol)
        sig, il, iu = K.row_sigma(it.zl, it.zu, it.sl, it.su, nlp.hasl, nlp.hasu)
        nlp.factor(it.y, sig)
        lin = Linear(lin_gf, rp, sig, il, iu)
        pair = probe_mu(nlp, it, lin, bar, err) if bar.free else None
        tau = max(_TAU_MIN, 1.0 - bar.mu)
        step = _free_step(nlp, it, lin, pair, bar.mu, tau) if pair is not None else \
            direction(nlp, it, lin, bar.mu, tau, rp)
        verdict, point, step, alpha = filter_line_search(nlp, it, lin, bar, err, tau, step)
        if not verdict:
            return _line_search_exit(it, w, err, o.acceptable_tol, stationary)
        if o.verbose:
            print(f"      alpha={alpha:.3g} a_max={step.a_max:.3g} a_z={step.a_z:.3g} "
                  f"f-type={verdict == 2}")
        assert point is not None          # an accepted trial point has b > 0
        accept(nlp, it, point, step, alpha, bar.mu)
        if bar.free:
            bar.refs.append(err.total)
            if len(bar.refs) > _KKT_RED_ITERS:
                bar.refs.pop(0)


# ------------------------------------------------------------- the loop, compiled steps
#: the method's constants in the order of the kernels' K_* indices
#: (flextopp.solvers._banded_kernels, "an iteration of the main NLP, whole")
_CONSTANTS = np.array([_TAU_MIN, _KAPPA_SIGMA, _KAPPA_D, _S_MAX, _GAMMA_THETA, _GAMMA_PHI,
                       _DELTA_SW, _S_THETA, _S_PHI, _ETA_PHI, _GAMMA_ALPHA, _MAX_SOC,
                       _KAPPA_SOC, _MU_SAFE, _SIGMA_MAX, _KKT_RED_FACT, _KKT_RED_ITERS,
                       _MONO_INIT, _KAPPA_EPS, _KAPPA_MU, _THETA_MU, *INERTIA], dtype=float)
assert _CONSTANTS.size == K.K_SIZE
#: the compiled iteration (typed as a plain callable: numba's dispatcher stubs do not take
#: its 35 arguments)
_MAIN_ITERATION: Callable[..., tuple] = K.main_iteration


def _compiled_loop(nlp: Any, rows: tuple, it: Iterate, bar: Barrier, tol: float,
                   o: IpmOptions, budget: Budget) -> Exit:
    """The loop of :func:`_loop` for an NLP whose iteration is one compiled call
    (``nlp.compiled_rows()``: the main NLP, with the rows of closed-form spring laws; no
    stop or stationarity test): K.main_iteration runs steps 1-5 of the module docstring,
    the same arithmetic in the same order; the budget, the exits and the verbose lines stay
    here."""
    fs = np.zeros(K.F_SIZE)
    st = np.zeros(K.S_SIZE, dtype=np.int64)
    fs[K.F_F], fs[K.F_LOGSUM], fs[K.F_DAMPSUM] = it.f, it.logsum, it.dampsum
    fs[K.F_MU], fs[K.F_MU_MIN], fs[K.F_MU_MAX], fs[K.F_SWITCH] = \
        bar.mu, bar.mu_min, bar.mu_max, bar.kkt_switch
    fs[K.F_THETA_MAX], fs[K.F_THETA_MIN] = bar.theta_max, bar.theta_min
    fs[K.F_DELTA], fs[K.F_DELTA_LAST] = nlp._delta, nlp._delta_last
    st[K.S_FREE] = 1
    refs = np.zeros(_KKT_RED_ITERS)
    # (at most one entry a line search, and one where the filter was reset)
    filt = np.empty((max(budget.max_iter - budget.iterations, 0) + 2, 2))
    filt[0] = (bar.theta_max, -np.inf)
    st[K.S_NFILT] = 1
    x, r = it.x, it.r
    X, bg = nlp.point_data(x)
    ss = K.no_state()               # (the spring rows' jets at x: computed at the first)
    _ensure_compiled((*rows, x, r, X, bg, ss, it.s, it.sl, it.su, it.y, it.zl, it.zu, fs, st,
                      refs, filt, tol, o.acceptable_tol, o.acceptable_iter, _CONSTANTS),
                     rows[10] is not None, budget)
    code = K.IT_CONTINUE
    try:
        while True:
            limit = budget.tick()
            if limit is not None:
                return Exit(limit, budget.last, f"{limit.value} after {budget.iterations} "
                            "iterations")
            budget.last = nlp.c_of(x)
            before = (fs[K.F_F], fs[K.F_MU], st[K.S_FREE], fs[K.F_DELTA]) if o.verbose \
                else ()
            code, xn, rn, Xn, bgn, ssn = _MAIN_ITERATION(
                *rows, x, r, X, bg, ss, it.s, it.sl, it.su, it.y, it.zl, it.zu, fs, st, refs,
                filt, tol, o.acceptable_tol, o.acceptable_iter, _CONSTANTS)
            if o.verbose:
                _print_iteration(budget.iterations, before, fs, st, code)
            if code != K.IT_CONTINUE:
                break
            x, r, X, bg, ss = xn, rn, Xn, bgn, ssn
    finally:
        it.x, it.r = x, r
        it.f, it.logsum, it.dampsum = fs[K.F_F], fs[K.F_LOGSUM], fs[K.F_DAMPSUM]
        bar.mu = float(fs[K.F_MU])
        nlp._delta, nlp._delta_last = float(fs[K.F_DELTA]), float(fs[K.F_DELTA_LAST])
    total = float(fs[K.F_TOTAL])
    if code == K.IT_OPTIMAL:
        return Exit(SolveOutcome.OPTIMAL, x, "optimal" if total <= tol else
                    "solved to acceptable level", total, final=it.snapshot(bar.mu))
    if code == K.IT_LINE_SEARCH:
        if total <= o.acceptable_tol:
            return Exit(SolveOutcome.OPTIMAL, x, "solved to acceptable level (line search)",
                        total)
        return Exit(SolveOutcome.FAILURE, x, "line search failed", total)
    raise Failure(INERTIA_FAILED)


#: the variants of the compiled iteration this process has loaded (with spring rows or
#: without: the argument types of a variant do not change from one NLP to the next)
_LOADED: set[bool] = set()


def _ensure_compiled(args: tuple, springs: bool, budget: Budget) -> None:
    """The compiled iteration for the types of ``args``, loaded from numba's on-disk cache
    (a new process: once) or compiled (a fresh install: tens of seconds, once) before the
    first iteration, and the budget's deadline moved by the time it took: a solve's wall
    time is the method's, not the loading of its code.  Once per variant and process (the
    types of 35 arguments cost ~0.5 ms to find, a tenth of a small solve)."""
    if springs in _LOADED:
        return
    import numba
    sig = tuple(numba.typeof(a) for a in args)
    if sig not in K.main_iteration.overloads:
        t0 = time.perf_counter()
        K.main_iteration.compile(sig)
        budget.deadline += time.perf_counter() - t0
    _LOADED.add(springs)


def _print_iteration(k: int, before: tuple, fs: np.ndarray, st: np.ndarray, code: int
                     ) -> None:
    """The verbose lines of :func:`_loop` for one compiled iteration: the iterate's
    objective, KKT errors, mu, mode and shift as it began, then the step taken."""
    f, mu, free, delta = before
    print(f"{k:4d} f={f:.10f} pr={fs[K.F_PRIMAL]:.2e} du={fs[K.F_DUAL]:.2e} "
          f"co={fs[K.F_COMP]:.2e} mu={mu:.2e} {'free' if free else 'mono'} d={delta:.1e}")
    if code == K.IT_CONTINUE:
        print(f"      alpha={fs[K.F_ALPHA]:.3g} a_max={fs[K.F_AMAX]:.3g} a_z={fs[K.F_AZ]:.3g} "
              f"f-type={st[K.S_VERDICT] == 2}")
