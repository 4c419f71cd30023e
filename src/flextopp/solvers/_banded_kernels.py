"""Compiled per-point kernels of :mod:`flextopp.solvers.banded`.

Every kernel loops over the evaluation points e (each with its 4 x 5 block SE[e] mapping
the 5 coefficients c[colE[e]:colE[e] + 5] to x = (b, a1, a2, a3)) and over the row
families f (constraint, joint) with coefficients C[e, f, :] on the monomials
mu = (1, b, a1, a2, a3, b*b, a1*b, a2*b, a3*b, a1*a1, a1*a2) of core/quantities.py; rows
with ``sq[f]`` carry the factor sqrt(b).  Row order everywhere: point-major (E * R, row
e * R + f, so that the inner loops run over contiguous memory), then
the E rows b(u_e) >= B_MIN, then the G rows b(u_g) >= B_MIN at the Gauss points.

Why numba: a vectorised NumPy version of the same kernels took 4.5 ms an iteration on
qb-2dof ED at N = 150, these ~0.45 ms; each batched NumPy operation over the ~360 points'
4 x 4 blocks costs tens of microseconds whatever its arithmetic (docs/method.md, section 9).
The kernels are compiled once into numba's on-disk cache (``cache=True``), so a new
process loads them (~0.25 s once) instead of compiling them (~6 s).  They use numba's
NumPy error model (``error_model="numpy"``): no zero-division checks inside the loops (the
iterates never divide by zero; an inf or NaN is rejected by the line search).  The fused
kernels (``main_values``, ``linearize``, ``band_factor``, ``newton_pair`` ...) make one
call of each stage of an iteration of the main NLP, and ``main_iteration`` one call of a
whole iteration (a robot with linear springs: flextopp.solvers.ipm's compiled loop).

The module is longer than the others (~1150 lines) on purpose: the kernels share small
``@njit`` helpers that numba inlines into each of them, and they are compiled into one
on-disk cache; split across modules they would be loaded, and on a fresh install compiled,
module by module.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any, Iterator

import numpy as np
from numba import njit

from ..core.spring_kernels import jets as law_jets, values_jets as law_values_jets

#: no fast-math flags: every kernel's arithmetic is the source's, strict IEEE operations in
#: the order written.  With LLVM's reassociation and contraction (FMA) flags the same
#: kernel gave results that differed in the last bits by the module it was compiled into
#: (the copy linked into main_iteration fused other multiply-adds than the kernel called
#: alone), so that the compiled iteration and the Python loop of flextopp.solvers.ipm drifted
#: apart by round-off; without them the two are the same to the last bit (a test), at 3-7 %
#: of an iteration's time (measured side by side in one process, docs/method.md section 9)
_FAST = False

__all__ = ["blas_single_thread", "point_states", "gauss_b", "family_values", "family_grads",
           "objective_derivs", "jt_vec", "j_vec", "assemble", "add_point_blocks", "band_gauss",
           "scatter_gauss", "spring_parts", "spring_blocks",
           "main_values", "linearize", "band_factor", "band_solve", "newton_step",
           "newton_pair", "combine"]


class _Controller:
    """One lazily created :class:`threadpoolctl.ThreadpoolController` (creating one scans
    the loaded libraries, ~1 ms; limiting through it costs ~20 us).  A cache of size one:
    it is created on the first solve and never replaced."""

    instance: Any = None

    @classmethod
    def get(cls) -> Any:
        if cls.instance is None:
            from threadpoolctl import ThreadpoolController
            cls.instance = ThreadpoolController()
        return cls.instance


@contextlib.contextmanager
def blas_single_thread() -> Iterator[None]:
    """BLAS limited to one thread inside the block, the caller's setting restored after
    (on 2 busy cores OpenBLAS's threads made a banded solve ~100x slower)."""
    with _Controller.get().limit(limits=1, user_api="blas"):
        yield


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def point_states(colE, SE, c):  # pragma: no cover - compiled
    """(E, 4): (b, a1, a2, a3) at the evaluation points."""
    E = colE.size
    X = np.zeros((E, 4))
    for e in range(E):
        j = colE[e]
        for d in range(4):
            acc = 0.0
            for k in range(5):
                acc += SE[e, d, k] * c[j + k]
            X[e, d] = acc
    return X


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def gauss_b(colG, SG, c):  # pragma: no cover - compiled
    """(G,): b at the Gauss points."""
    G = colG.size
    out = np.zeros(G)
    for g in range(G):
        j = colG[g]
        acc = 0.0
        for k in range(5):
            acc += SG[g, k] * c[j + k]
        out[g] = acc
    return out


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _poly(Cf, b, a1, a2, a3):  # pragma: no cover - compiled
    return (Cf[0] + Cf[1] * b + Cf[2] * a1 + Cf[3] * a2 + Cf[4] * a3 + Cf[5] * b * b
            + Cf[6] * a1 * b + Cf[7] * a2 * b + Cf[8] * a3 * b + Cf[9] * a1 * a1
            + Cf[10] * a1 * a2)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def family_values(C, sq, X, out):  # pragma: no cover - compiled
    """Values of the R * E constraint rows into out[:R * E]."""
    E, R = C.shape[0], C.shape[1]
    for e in range(E):
        b, a1, a2, a3 = X[e, 0], X[e, 1], X[e, 2], X[e, 3]
        sb = math.sqrt(b)
        for f in range(R):
            p = _poly(C[e, f], b, a1, a2, a3)
            out[e * R + f] = p * sb if sq[f] else p


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _grad(Cf, b, a1, a2, a3, g):  # pragma: no cover - compiled
    g[0] = Cf[1] + 2 * Cf[5] * b + Cf[6] * a1 + Cf[7] * a2 + Cf[8] * a3
    g[1] = Cf[2] + Cf[6] * b + 2 * Cf[9] * a1 + Cf[10] * a2
    g[2] = Cf[3] + Cf[7] * b + Cf[10] * a1
    g[3] = Cf[4] + Cf[8] * b


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def family_grads(C, sq, X):  # pragma: no cover - compiled
    """(E, R, 4): gradients of the constraint rows with respect to (b, a1, a2, a3)."""
    E, R = C.shape[0], C.shape[1]
    gr = np.zeros((E, R, 4))
    g = np.zeros(4)
    for e in range(E):
        b, a1, a2, a3 = X[e, 0], X[e, 1], X[e, 2], X[e, 3]
        sb = math.sqrt(b)
        for f in range(R):
            Cf = C[e, f]
            _grad(Cf, b, a1, a2, a3, g)
            if sq[f]:
                p = _poly(Cf, b, a1, a2, a3)
                gr[e, f, 0] = sb * g[0] + p / (2 * sb)
                for d in range(1, 4):
                    gr[e, f, d] = sb * g[d]
            else:
                for d in range(4):
                    gr[e, f, d] = g[d]
    return gr


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def objective_derivs(colG, SG, wG, bg, n):  # pragma: no cover - compiled
    """Gradient (n,) of T = sum w / sqrt(b_g) and the second derivatives 3/4 w b^-5/2
    (G,) of its terms."""
    grad = np.zeros(n)
    h = np.zeros(colG.size)
    for g in range(colG.size):
        ib = 1.0 / bg[g]
        t = wG[g] / math.sqrt(bg[g])
        d1 = -0.5 * t * ib
        h[g] = 0.75 * t * ib * ib
        j = colG[g]
        for k in range(5):
            grad[j + k] += SG[g, k] * d1
    return grad, h


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def jt_vec(colE, SE, colG, SG, gr, v, E, n):  # pragma: no cover - compiled
    """J' v for a vector v over all rows."""
    R = gr.shape[1]
    out = np.zeros(n)
    q = np.zeros(4)
    for e in range(E):
        for d in range(4):
            q[d] = 0.0
        for f in range(R):
            vf = v[e * R + f]
            for d in range(4):
                q[d] += vf * gr[e, f, d]
        q[0] += v[R * E + e]
        j = colE[e]
        for k in range(5):
            acc = 0.0
            for d in range(4):
                acc += SE[e, d, k] * q[d]
            out[j + k] += acc
    base = R * E + E
    for g in range(colG.size):
        j = colG[g]
        for k in range(5):
            out[j + k] += SG[g, k] * v[base + g]
    return out


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def j_vec(colE, SE, colG, SG, gr, dc, E):  # pragma: no cover - compiled
    """J dc over all rows."""
    R = gr.shape[1]
    G = colG.size
    out = np.zeros(R * E + E + G)
    dx = np.zeros(4)
    for e in range(E):
        j = colE[e]
        for d in range(4):
            acc = 0.0
            for k in range(5):
                acc += SE[e, d, k] * dc[j + k]
            dx[d] = acc
        for f in range(R):
            out[e * R + f] = (gr[e, f, 0] * dx[0] + gr[e, f, 1] * dx[1]
                              + gr[e, f, 2] * dx[2] + gr[e, f, 3] * dx[3])
        out[R * E + e] = dx[0]
    base = R * E + E
    for g in range(G):
        j = colG[g]
        acc = 0.0
        for k in range(5):
            acc += SG[g, k] * dc[j + k]
        out[base + g] = acc
    return out


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _add_block(S, A, j, ab, T):  # pragma: no cover - compiled
    """ab[:, j:j + 5] += the lower band of S' A S (S: a point's 4 x 5 state map, A: a
    symmetric 4 x 4 block in the states; T: 4 x 5 workspace)."""
    for x in range(4):
        for bb in range(5):
            acc = 0.0
            for yy in range(4):
                acc += A[x, yy] * S[yy, bb]
            T[x, bb] = acc
    for aa in range(5):
        for bb in range(aa + 1):
            acc = 0.0
            for x in range(4):
                acc += S[x, aa] * T[x, bb]
            ab[aa - bb, j + bb] += acc


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def assemble(colE, SE, colG, SG, C, sq, X, bg, gr, r, y, sig, gauss_h, n):  # pragma: no cover
    """Lower band (5, n) of sum_rows (y_i Hess(row_i) + sig_i grad(row_i) grad(row_i)')
    + sum_g gauss_h[g] grad(b_g) grad(b_g)': the Newton matrix W + J' Sigma J.  r: the row
    values (a sqrt row is sqrt(b) P, so P = r / sqrt(b) and grad P follows from grad r)."""
    E, R = C.shape[0], C.shape[1]
    ab = np.zeros((5, n))
    A = np.zeros((4, 4))
    T = np.zeros((4, 5))
    h = np.zeros(6)
    q = np.zeros(4)
    for e in range(E):
        b = X[e, 0]
        sb = math.sqrt(b)
        for k in range(6):
            h[k] = 0.0
        for d in range(4):
            q[d] = 0.0
        yp = 0.0
        a00 = 0.0; a10 = 0.0; a11 = 0.0; a20 = 0.0; a21 = 0.0; a22 = 0.0
        a30 = 0.0; a31 = 0.0; a32 = 0.0; a33 = 0.0
        for f in range(R):
            i = e * R + f
            yi = y[i]
            g0 = gr[e, f, 0]; g1 = gr[e, f, 1]; g2 = gr[e, f, 2]; g3 = gr[e, f, 3]
            if sq[f]:
                # row = sqrt(b) P: Hess = sqrt(b) Hess P + (e_b gP' + gP e_b') / (2 sqrt b)
                #                          - P / (4 b sqrt b) e_b e_b'
                p = r[i] / sb
                w = yi * sb
                c2 = yi / (2 * b)            # y / (2 sqrt b) times gP = g / sqrt b
                q[0] += c2 * (g0 - p / (2 * sb))
                q[1] += c2 * g1
                q[2] += c2 * g2
                q[3] += c2 * g3
                yp += yi * p
            else:
                w = yi
            Cf = C[e, f]
            h[0] += w * Cf[5]; h[1] += w * Cf[6]; h[2] += w * Cf[7]
            h[3] += w * Cf[8]; h[4] += w * Cf[9]; h[5] += w * Cf[10]
            si = sig[i]
            a00 += si * g0 * g0
            a10 += si * g1 * g0; a11 += si * g1 * g1
            a20 += si * g2 * g0; a21 += si * g2 * g1; a22 += si * g2 * g2
            a30 += si * g3 * g0; a31 += si * g3 * g1; a32 += si * g3 * g2
            a33 += si * g3 * g3
        A[0, 0] = a00 + 2 * h[0] + 2 * q[0] - yp / (4 * b * sb) + sig[R * E + e]
        A[1, 0] = a10 + h[1] + q[1]
        A[2, 0] = a20 + h[2] + q[2]
        A[3, 0] = a30 + h[3] + q[3]
        A[1, 1] = a11 + 2 * h[4]
        A[2, 1] = a21 + h[5]
        A[2, 2] = a22
        A[3, 1] = a31
        A[3, 2] = a32
        A[3, 3] = a33
        for x in range(4):
            for yy in range(x + 1, 4):
                A[x, yy] = A[yy, x]
        _add_block(SE[e], A, colE[e], ab, T)
    base = R * E + E
    for gg in range(colG.size):
        cg = gauss_h[gg] + sig[base + gg]
        j = colG[gg]
        for aa in range(5):
            sa = cg * SG[gg, aa]
            for bb in range(aa + 1):
                ab[aa - bb, j + bb] += sa * SG[gg, bb]
    return ab


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def add_point_blocks(colE, SE, A, ab):  # pragma: no cover - compiled
    """ab += the lower band of sum_e SE[e]' A[e] SE[e] (A: (E, 4, 4) symmetric per-point
    blocks in the states, e.g. the Hessians and outer products of the rows of nonlinear
    springs)."""
    T = np.zeros((4, 5))
    for e in range(colE.size):
        _add_block(SE[e], A[e], colE[e], ab, T)
    return ab


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def band_gauss(colG, SG, coef, n):  # pragma: no cover - compiled
    """Lower band (5, n) of sum_g coef[g] SG[g] SG[g]'."""
    ab = np.zeros((5, n))
    for gg in range(colG.size):
        j = colG[gg]
        for aa in range(5):
            for bb in range(aa + 1):
                ab[aa - bb, j + bb] += coef[gg] * SG[gg, aa] * SG[gg, bb]
    return ab


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def scatter_gauss(colG, SG, v, n):  # pragma: no cover - compiled
    """sum_g v[g] SG[g] scattered to the coefficients (n,)."""
    out = np.zeros(n)
    for gg in range(colG.size):
        j = colG[gg]
        for k in range(5):
            out[j + k] += SG[gg, k] * v[gg]
    return out


# ----------------------------------------------------------------------------- rows
# Per-row vectors of the primal-dual method: slack s, gaps sl = s - lo and su = hi - s
# (meaningful where hasl / hasu), bound multipliers zl, zu (zero where the bound is absent),
# constraint multipliers y.  Damping of slacks with one finite bound: kd * mu * (+1 lower
# only, -1 upper only), IPOPT's kappa_d term of the barrier function.

@njit(cache=True, error_model="numpy", fastmath=_FAST)
def row_stats(y, zl, zu, sl, su, r, s, hasl, hasu, mu):  # pragma: no cover - compiled
    """(sum |y|, sum z, max |-y - zl + zu|, max |r - s|, sum |r - s|, max compl,
    sum compl, max |compl - mu|, number of bounds)."""
    sy = 0.0; sz = 0.0; mrs = 0.0; mrp = 0.0; th = 0.0; mc = 0.0; scm = 0.0; mcm = 0.0
    nb = 0
    for i in range(y.size):
        sy += abs(y[i])
        sz += zl[i] + zu[i]
        rs = abs(-y[i] - zl[i] + zu[i])
        if rs > mrs:
            mrs = rs
        rp = abs(r[i] - s[i])
        th += rp
        if rp > mrp:
            mrp = rp
        # the complementarity products of the lower and the upper bound
        for has, gap, z in ((hasl[i], sl[i], zl[i]), (hasu[i], su[i], zu[i])):
            if has:
                cc = gap * z
                nb += 1
                scm += cc
                mc = max(mc, cc)
                mcm = max(mcm, abs(cc - mu))
    return sy, sz, mrs, mrp, th, mc, scm, mcm, nb


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def row_sigma(zl, zu, sl, su, hasl, hasu):  # pragma: no cover - compiled
    """Sigma = zl / sl + zu / su and the inverse gaps 1 / sl, 1 / su (0 where absent)."""
    m = zl.size
    sig = np.zeros(m); il = np.zeros(m); iu = np.zeros(m)
    for i in range(m):
        v = 0.0
        if hasl[i]:
            il[i] = 1.0 / sl[i]
            v += zl[i] * il[i]
        if hasu[i]:
            iu[i] = 1.0 / su[i]
            v += zu[i] * iu[i]
        sig[i] = v
    return sig, il, iu


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def row_rhs(sig, rp, il, iu, onlyl, onlyu, mu, kd):  # pragma: no cover - compiled
    """v = Sigma (r - s) - mu / sl + mu / su + damping: the Newton right-hand side is
    -grad f - J' v."""
    m = sig.size
    out = np.zeros(m)
    for i in range(m):
        v = sig[i] * rp[i] + mu * (iu[i] - il[i])
        if onlyl[i]:
            v += kd * mu
        elif onlyu[i]:
            v -= kd * mu
        out[i] = v
    return out


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def row_recover(jdc, rp, sig, y, sl, su, il, iu, zl, zu, hasl, hasu, onlyl, onlyu, mu, kd,
                tau):  # pragma: no cover - compiled
    """Slack and multiplier steps from dc (via jdc = J dc), the fraction-to-the-boundary
    step lengths (primal, dual) and the directional derivative of the barrier terms."""
    m = jdc.size
    ds = np.zeros(m); dy = np.zeros(m); dzl = np.zeros(m); dzu = np.zeros(m)
    ap = 1.0; ad = 1.0; gphi = 0.0
    for i in range(m):
        d = jdc[i] + rp[i]
        ds[i] = d
        gb = mu * (iu[i] - il[i])
        if onlyl[i]:
            gb += kd * mu
        elif onlyu[i]:
            gb -= kd * mu
        if hasl[i]:
            dz = mu * il[i] - zl[i] - zl[i] * il[i] * d
            dzl[i] = dz
            if d < 0 and -tau * sl[i] > ap * d:
                ap = -tau * sl[i] / d
            if dz < 0 and -tau * zl[i] > ad * dz:
                ad = -tau * zl[i] / dz
        if hasu[i]:
            dz = mu * iu[i] - zu[i] + zu[i] * iu[i] * d
            dzu[i] = dz
            if d > 0 and tau * su[i] < ap * d:
                ap = tau * su[i] / d
            if dz < 0 and -tau * zu[i] > ad * dz:
                ad = -tau * zu[i] / dz
        # g_s = y + mu / sl - mu / su - damping = y - gb
        dy[i] = sig[i] * d - y[i] + gb
        gphi += gb * d
    return ds, dy, dzl, dzu, ap, ad, gphi


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def row_trial(rt, s, ds, alpha, sl, su, hasl, hasu, onlyl, onlyu):  # pragma: no cover
    """(ok, theta, sum log(gaps), damping sum) at the trial slacks s + alpha ds: ok is
    False where a gap is not positive; theta = sum |r - s|; the barrier terms are
    -mu * logsum + kd * mu * dampsum.  The gaps are updated as gaps (sl + alpha ds,
    su - alpha ds), not recomputed from s, so that a gap of 1e-20 next to bounds of order
    one survives the step.  log of a running product whose exponent is split off (frexp)
    whenever it leaves [1e-50, 1e50]: one log per call instead of one per gap."""
    th = 0.0
    damp = 0.0
    prod = 1.0
    expo = 0
    for i in range(s.size):
        st = s[i] + alpha * ds[i]
        th += abs(rt[i] - st)
        if hasl[i]:
            g = sl[i] + alpha * ds[i]
            if not g > 0:
                return False, th, 0.0, 0.0
            prod *= g
        if hasu[i]:
            g = su[i] - alpha * ds[i]
            if not g > 0:
                return False, th, 0.0, 0.0
            prod *= g
        if onlyl[i]:
            damp += st
        elif onlyu[i]:
            damp -= st
        if not 1e-50 <= prod <= 1e50:   # (two gaps in [1e-125, 1e125] then cannot under-
            mant, e = math.frexp(prod)  # or overflow it)
            prod = mant
            expo += e
    return True, th, math.log(prod) + expo * math.log(2.0), damp


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def row_accept(s, ds, alpha, y, dy, zl, dzl, zu, dzu, az, hasl, hasu, mu, ksig, sl,
               su):  # pragma: no cover - compiled
    """The step, in place: s and the gaps with alpha, y with alpha, z with az; z kept
    within [mu / (ksig gap), ksig mu / gap] (IPOPT's kappa_Sigma safeguard)."""
    for i in range(s.size):
        s[i] += alpha * ds[i]
        y[i] += alpha * dy[i]
        if hasl[i]:
            sl[i] += alpha * ds[i]
            z = zl[i] + az * dzl[i]
            zl[i] = min(max(z, mu / (ksig * sl[i])), ksig * mu / sl[i])
        if hasu[i]:
            su[i] -= alpha * ds[i]
            z = zu[i] + az * dzu[i]
            zu[i] = min(max(z, mu / (ksig * su[i])), ksig * mu / su[i])


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def affine_mu(jdc, rp, sl, su, il, iu, zl, zu, hasl, hasu):  # pragma: no cover - compiled
    """Mehrotra's probe: the average complementarity after the affine-scaling step (the
    Newton step for mu = 0 with jdc = J dc, taken to the boundary, tau = 1).  One pass:
    the complementarity after steps (ap, ad) is S0 + ap S1 + ad S2 + ap ad S3, whose four
    sums do not depend on the step lengths."""
    m = jdc.size
    ap = 1.0; ad = 1.0
    s0 = 0.0; s1 = 0.0; s2 = 0.0; s3 = 0.0
    nb = 0
    for i in range(m):
        d = jdc[i] + rp[i]
        if hasl[i]:
            dz = -zl[i] - zl[i] * il[i] * d
            if d < 0 and -sl[i] > ap * d:
                ap = -sl[i] / d
            if dz < 0 and -zl[i] > ad * dz:
                ad = -zl[i] / dz
            # (sl + ap d)(zl + ad dz)
            s0 += sl[i] * zl[i]; s1 += d * zl[i]; s2 += sl[i] * dz; s3 += d * dz
            nb += 1
        if hasu[i]:
            dz = -zu[i] + zu[i] * iu[i] * d
            if d > 0 and su[i] < ap * d:
                ap = su[i] / d
            if dz < 0 and -zu[i] > ad * dz:
                ad = -zu[i] / dz
            # (su - ap d)(zu + ad dz)
            s0 += su[i] * zu[i]; s1 -= d * zu[i]; s2 += su[i] * dz; s3 -= d * dz
            nb += 1
    return (s0 + ap * s1 + ad * s2 + ap * ad * s3) / max(nb, 1)


# ----------------------------------------------------------------------------- fused steps
# One call per stage of an iteration of the main NLP (values at a trial point; the
# linearisation; the Newton matrix and its factor; a Newton direction), so that the
# per-iteration cost is the arithmetic and not ~15 kernel dispatches with Python glue
# between them (docs/method.md, section 9).

@njit(cache=True, error_model="numpy", fastmath=_FAST)
def main_values(colE, SE, colG, SG, wG, C, sq, x, m):  # pragma: no cover - compiled
    """(ok, rows (m,), point states X (E, 4), b at the Gauss points (G,), T): the rows in
    the flat order of the module docstring; ok is False (and the rest meaningless) where
    b <= 0 at some evaluation or Gauss point."""
    X = point_states(colE, SE, x)
    bg = gauss_b(colG, SG, x)
    E, G = X.shape[0], bg.size
    r = np.empty(m)
    for e in range(E):
        if not X[e, 0] > 0:
            return False, r, X, bg, 0.0
    for g in range(G):
        if not bg[g] > 0:
            return False, r, X, bg, 0.0
    family_values(C, sq, X, r)
    nl = m - E - G
    for e in range(E):
        r[nl + e] = X[e, 0]
    f = 0.0
    for g in range(G):
        r[nl + E + g] = bg[g]
        f += wG[g] / math.sqrt(bg[g])
    return True, r, X, bg, f


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def linearize(colE, SE, colG, SG, wG, C, sq, X, bg, y, n):  # pragma: no cover - compiled
    """Row gradients gr (E, R, 4), objective gradient gf (n,), the Gauss terms' second
    derivatives (G,), the dual residual gf + J' y (n,) and its largest magnitude."""
    gr = family_grads(C, sq, X)
    gf, h = objective_derivs(colG, SG, wG, bg, n)
    rd = jt_vec(colE, SE, colG, SG, gr, y, X.shape[0], n)
    mx = 0.0
    for k in range(n):
        rd[k] += gf[k]
        mx = max(mx, abs(rd[k]))
    return gr, gf, h, rd, mx


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _chol_band(ab, shift, cb):  # pragma: no cover - compiled
    """Lower banded Cholesky (bandwidth 4, LAPACK's lower band storage ab[i - j, j]) of
    ab + shift I into cb; False when a pivot is not positive (not positive definite).
    The right-looking unblocked algorithm of LAPACK's dpbtf2."""
    n = ab.shape[1]
    for j in range(n):
        for i in range(5):
            cb[i, j] = ab[i, j]
        cb[0, j] += shift
    for j in range(n):
        d = cb[0, j]
        if not d > 0:
            return False
        d = math.sqrt(d)
        cb[0, j] = d
        lim = min(4, n - 1 - j)
        inv = 1.0 / d
        for i in range(1, lim + 1):
            cb[i, j] *= inv
        for k in range(1, lim + 1):
            ljk = cb[k, j]
            for ll in range(k, lim + 1):
                cb[ll - k, j + k] -= cb[ll, j] * ljk
    return True


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def band_solve(cb, rhs):  # pragma: no cover - compiled
    """x with L L' x = rhs, L the factor of _chol_band."""
    n = rhs.size
    x = rhs.copy()
    for j in range(n):
        x[j] /= cb[0, j]
        xj = x[j]
        for i in range(1, min(4, n - 1 - j) + 1):
            x[j + i] -= cb[i, j] * xj
    for j in range(n - 1, -1, -1):
        acc = x[j]
        for i in range(1, min(4, n - 1 - j) + 1):
            acc -= cb[i, j] * x[j + i]
        x[j] = acc / cb[0, j]
    return x


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def band_factor(ab, delta_last, d0, dmin, dmax, kminus, kplus, kplus_first):  # pragma: no cover
    """(factor, delta, ok): the factor of ab + delta I for the smallest delta of IPOPT's
    inertia-correction sequence that succeeds (0 first, then d0 or kminus * delta_last,
    growing kplus_first times the first time and kplus times after); ok False when even
    dmax fails."""
    cb = np.empty_like(ab)
    if _chol_band(ab, 0.0, cb):
        return cb, 0.0, True
    first = delta_last == 0.0
    delta = d0 if first else max(dmin, kminus * delta_last)
    while delta <= dmax:
        if _chol_band(ab, delta, cb):
            return cb, delta, True
        delta *= kplus_first if first else kplus
    return cb, delta, False


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def newton_step(colE, SE, colG, SG, gr, cb, gf, sig, rp, il, iu, onlyl, onlyu, mu, kd,
                E):  # pragma: no cover - compiled
    """The Newton step dc = (W + J' Sigma J)^-1 (-grad f - J' v) (v: row_rhs) from the
    factor cb, and J dc over all rows."""
    n = gf.size
    v = row_rhs(sig, rp, il, iu, onlyl, onlyu, mu, kd)
    rhs = jt_vec(colE, SE, colG, SG, gr, v, E, n)
    for k in range(n):
        rhs[k] = -gf[k] - rhs[k]
    dx = band_solve(cb, rhs)
    return dx, j_vec(colE, SE, colG, SG, gr, dx, E)



@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _mu_part(i, il, iu, onlyl, onlyu, kd):  # pragma: no cover - compiled
    """Row i's coefficient of mu in row_rhs: 1/su - 1/sl, plus the damping of a one-sided
    row."""
    v = iu[i] - il[i]
    if onlyl[i]:
        v += kd
    elif onlyu[i]:
        v -= kd
    return v


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def newton_pair(colE, SE, colG, SG, gr, cb, gf, sig, rp, il, iu, onlyl, onlyu, kd,
                E):  # pragma: no cover - compiled
    """The Newton step is affine in mu: dc(mu) = dc0 + mu dc1 (row_rhs is sig rp plus mu
    times (1/su - 1/sl + damping)).  Both parts, and J dc0, J dc1, in one pass: the probe
    of Mehrotra's rule needs dc(0), the step dc(mu) for the mu it picks."""
    n = gf.size
    m = sig.size
    R = gr.shape[1]
    G = colG.size
    out0 = np.zeros(n)
    out1 = np.zeros(n)
    q0 = np.zeros(4)
    q1 = np.zeros(4)
    for e in range(E):
        for d in range(4):
            q0[d] = 0.0
            q1[d] = 0.0
        for f in range(R):
            i = e * R + f
            v1 = _mu_part(i, il, iu, onlyl, onlyu, kd)
            v0 = sig[i] * rp[i]
            for d in range(4):
                g = gr[e, f, d]
                q0[d] += v0 * g
                q1[d] += v1 * g
        i = R * E + e
        v1 = _mu_part(i, il, iu, onlyl, onlyu, kd)
        q0[0] += sig[i] * rp[i]
        q1[0] += v1
        j = colE[e]
        for k in range(5):
            a0 = 0.0
            a1 = 0.0
            for d in range(4):
                a0 += SE[e, d, k] * q0[d]
                a1 += SE[e, d, k] * q1[d]
            out0[j + k] += a0
            out1[j + k] += a1
    base = R * E + E
    for g in range(G):
        i = base + g
        v1 = _mu_part(i, il, iu, onlyl, onlyu, kd)
        v0 = sig[i] * rp[i]
        j = colG[g]
        for k in range(5):
            out0[j + k] += SG[g, k] * v0
            out1[j + k] += SG[g, k] * v1
    for k in range(n):
        out0[k] = -gf[k] - out0[k]
        out1[k] = -out1[k]
    dx0 = band_solve(cb, out0)
    dx1 = band_solve(cb, out1)
    j0 = np.zeros(m)
    j1 = np.zeros(m)
    x0 = np.zeros(4)
    x1 = np.zeros(4)
    for e in range(E):
        j = colE[e]
        for d in range(4):
            a0 = 0.0
            a1 = 0.0
            for k in range(5):
                a0 += SE[e, d, k] * dx0[j + k]
                a1 += SE[e, d, k] * dx1[j + k]
            x0[d] = a0
            x1[d] = a1
        for f in range(R):
            j0[e * R + f] = (gr[e, f, 0] * x0[0] + gr[e, f, 1] * x0[1]
                             + gr[e, f, 2] * x0[2] + gr[e, f, 3] * x0[3])
            j1[e * R + f] = (gr[e, f, 0] * x1[0] + gr[e, f, 1] * x1[1]
                             + gr[e, f, 2] * x1[2] + gr[e, f, 3] * x1[3])
        j0[R * E + e] = x0[0]
        j1[R * E + e] = x1[0]
    for g in range(G):
        j = colG[g]
        a0 = 0.0
        a1 = 0.0
        for k in range(5):
            a0 += SG[g, k] * dx0[j + k]
            a1 += SG[g, k] * dx1[j + k]
        j0[base + g] = a0
        j1[base + g] = a1
    return dx0, dx1, j0, j1


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def combine(a0, a1, mu):  # pragma: no cover - compiled
    """a0 + mu a1."""
    out = np.empty(a0.size)
    for i in range(a0.size):
        out[i] = a0[i] + mu * a1[i]
    return out


# ------------------------------------------------------------ rows of nonlinear springs
# A spring row is x = base + w0 z(E) + w1 h'(E) L1 + w2 h''(E) L2^2 (core/elastic.py; z = h
# but for a pair's motor torque) with
# inner linear forms base, E, L1, L2 among the inner families (C, sq) and h's derivatives
# at E given (numpy computes them: each spring law its own); idx[f] = (base, E, L1, L2),
# -1 for an absent L1 or L2.
@njit(cache=True, inline="always", error_model="numpy", fastmath=_FAST)
def _inner_jet(Cf, sq, b, a1, a2, a3, g, H):  # pragma: no cover - compiled
    """Value of one inner form; its gradient into g (4,) and Hessian into H (4, 4)."""
    p = _poly(Cf, b, a1, a2, a3)
    _grad(Cf, b, a1, a2, a3, g)
    for i in range(4):
        for j in range(4):
            H[i, j] = 0.0
    H[0, 0] = 2 * Cf[5]; H[1, 0] = Cf[6]; H[2, 0] = Cf[7]; H[3, 0] = Cf[8]
    H[1, 1] = 2 * Cf[9]; H[2, 1] = Cf[10]
    H[0, 1] = H[1, 0]; H[0, 2] = H[2, 0]; H[0, 3] = H[3, 0]; H[1, 2] = H[2, 1]
    if not sq:
        return p
    sb = math.sqrt(b)
    for i in range(4):
        for j in range(4):
            H[i, j] *= sb
    for i in range(4):
        H[0, i] += g[i] / (2 * sb)
        H[i, 0] += g[i] / (2 * sb)
    H[0, 0] -= p / (4 * b * sb)
    for i in range(4):
        g[i] *= sb
    g[0] += p / (2 * sb)
    return p * sb


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def spring_parts(C, sq, idx, W, h, z, X):  # pragma: no cover - compiled
    """The spring rows' values (P, F) and gradients (P, F, 4) in the states, and what their
    Hessians are made of (:func:`spring_blocks` contracts them with the multipliers): the
    inner forms' gradients iG (P, Fi, 4) and Hessians iH (P, Fi, 4, 4), and per row the
    chain rule's coefficients (P, F, 7): d val / d (E, L1, L2) and d2 val / d (EE, E L1,
    E L2, L2 L2).  C (P, Fi, 11) and sq (Fi,) the inner forms, W (P, F, 3) the weights,
    h (5, P, F) the inverse's derivatives at each row's E, z (3, P, F) those of the w0
    term's function (h's own, but for a pair's motor torque)."""
    P, F, Fi = X.shape[0], idx.shape[0], C.shape[1]
    val = np.zeros((P, F))
    grad = np.zeros((P, F, 4))
    iG = np.zeros((P, Fi, 4))
    iH = np.zeros((P, Fi, 4, 4))
    coef = np.zeros((P, F, 7))
    iv = np.zeros(Fi)
    g = np.zeros(4)
    H = np.zeros((4, 4))
    for p in range(P):
        b, a1, a2, a3 = X[p, 0], X[p, 1], X[p, 2], X[p, 3]
        for k in range(Fi):
            iv[k] = _inner_jet(C[p, k], sq[k], b, a1, a2, a3, g, H)
            for i in range(4):
                iG[p, k, i] = g[i]
                for j in range(4):
                    iH[p, k, i, j] = H[i, j]
        for f in range(F):
            kb, kE, k1, k2 = idx[f, 0], idx[f, 1], idx[f, 2], idx[f, 3]
            w0, w1, w2 = W[p, f, 0], W[p, f, 1], W[p, f, 2]
            h1, h2, h3, h4 = h[1, p, f], h[2, p, f], h[3, p, f], h[4, p, f]
            z0, z1, z2 = z[0, p, f], z[1, p, f], z[2, p, f]
            l1 = iv[k1] if k1 >= 0 else 0.0
            l2 = iv[k2] if k2 >= 0 else 0.0
            val[p, f] = iv[kb] + w0 * z0 + w1 * h1 * l1 + w2 * h2 * l2 * l2
            dE = w0 * z1 + w1 * h2 * l1 + w2 * h3 * l2 * l2
            d1 = w1 * h1
            d2 = 2.0 * w2 * h2 * l2
            coef[p, f, 0], coef[p, f, 1], coef[p, f, 2] = dE, d1, d2
            coef[p, f, 3] = w0 * z2 + w1 * h3 * l1 + w2 * h4 * l2 * l2
            coef[p, f, 4] = w1 * h2
            coef[p, f, 5] = 2.0 * w2 * h3 * l2
            coef[p, f, 6] = 2.0 * w2 * h2
            for i in range(4):
                gi = iG[p, kb, i] + dE * iG[p, kE, i]
                if k1 >= 0:
                    gi += d1 * iG[p, k1, i]
                if k2 >= 0:
                    gi += d2 * iG[p, k2, i]
                grad[p, f, i] = gi
    return val, grad, iG, iH, coef


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def spring_blocks(ys, ss, idx, grad, iG, iH, coef):  # pragma: no cover - compiled
    """(E, 4, 4): per point the sum over its spring rows f of y_f Hess_f + sig_f g_f g_f',
    Hess_f by the chain rule from :func:`spring_parts`' pieces: the inner Hessians
    weighted by d val / d (base, E, L1, L2), summed per inner form first, and the products
    of the inner gradients gE, g1, g2 weighted by the second derivatives in (E, L1, L2):
    eEE gE gE' + gE w' + w gE' + e22 g2 g2' with w = eE1 g1 + eE2 g2 (symmetric: the
    upper triangle, mirrored)."""
    E, F, Fi = ys.shape[0], ys.shape[1], iG.shape[1]
    A = np.zeros((E, 4, 4))
    cH = np.zeros(Fi)
    gE = np.zeros(4)
    w = np.zeros(4)
    g2 = np.zeros(4)
    g = np.zeros(4)
    for e in range(E):
        for k in range(Fi):
            cH[k] = 0.0
        for f in range(F):
            y, s = ys[e, f], ss[e, f]
            if y == 0.0:                # (no Hessian: a free row's may not be finite)
                for i in range(4):
                    for j in range(i, 4):
                        A[e, i, j] += s * grad[e, f, i] * grad[e, f, j]
                continue
            kb, kE, k1, k2 = idx[f, 0], idx[f, 1], idx[f, 2], idx[f, 3]
            cH[kb] += y
            cH[kE] += y * coef[e, f, 0]
            eEE, e22 = y * coef[e, f, 3], y * coef[e, f, 6]
            for i in range(4):
                gE[i] = iG[e, kE, i]
                g[i] = grad[e, f, i]
                w[i] = 0.0
                g2[i] = 0.0
            if k1 >= 0:
                cH[k1] += y * coef[e, f, 1]
                c = y * coef[e, f, 4]
                for i in range(4):
                    w[i] += c * iG[e, k1, i]
            if k2 >= 0:
                cH[k2] += y * coef[e, f, 2]
                c = y * coef[e, f, 5]
                for i in range(4):
                    g2[i] = iG[e, k2, i]
                    w[i] += c * g2[i]
            for i in range(4):
                for j in range(i, 4):
                    A[e, i, j] += (s * g[i] * g[j] + eEE * gE[i] * gE[j] + gE[i] * w[j]
                                   + w[i] * gE[j] + e22 * g2[i] * g2[j])
        for k in range(Fi):
            c = cH[k]
            if c != 0.0:
                for i in range(4):
                    for j in range(i, 4):
                        A[e, i, j] += c * iH[e, k, i, j]
        for i in range(4):
            for j in range(i):
                A[e, i, j] = A[e, j, i]
    return A


# ------------------------------------------------- an iteration of the main NLP, whole
# One call of main_iteration is one iteration of flextopp.solvers.ipm's method on the main
# NLP (with the rows of closed-form spring laws, below), from the linearisation to the
# accepted step: the same steps as ipm._loop's, in the same order, with the same arithmetic
# (strict IEEE operations in the order written, as everywhere in this module, so that the
# iterates are those of the Python loop to the last bit).  What stays in Python is the
# loop itself: the budget (iterations, wall time), the exits, the verbose lines.
#
# The method's constants come in ``kc`` (ipm.iteration_constants()); the iterate's scalars
# and the barrier's state in ``fs`` and ``st_`` (indices below), the last KKT errors of
# the free mode in ``refs``, the filter in ``filt`` (its first ``st_[_NFILT]`` rows).

# fs: the iterate's and the barrier's floats
F_F, F_LOGSUM, F_DAMPSUM, F_MU, F_MU_MIN, F_THETA_MAX, F_THETA_MIN, F_MU_MAX, F_SWITCH, \
    F_DELTA, F_DELTA_LAST, F_DUAL, F_PRIMAL, F_COMP, F_TOTAL, F_THETA, F_AVG, F_SC, \
    F_ALPHA, F_AMAX, F_AZ = range(21)
#: the length of fs
F_SIZE = 21
# st_: the barrier's mode, the number of refs and of filter entries, the acceptable count,
# the last line search's verdict (1 filter, 2 Armijo)
S_FREE, S_NREFS, S_NFILT, S_ACC, S_VERDICT = range(5)
S_SIZE = 5
# kc: the method's constants
(K_TAU_MIN, K_KAPPA_SIGMA, K_KAPPA_D, K_S_MAX, K_GAMMA_THETA, K_GAMMA_PHI, K_DELTA_SW,
 K_S_THETA, K_S_PHI, K_ETA_PHI, K_GAMMA_ALPHA, K_MAX_SOC, K_KAPPA_SOC, K_MU_SAFE,
 K_SIGMA_MAX, K_KKT_RED_FACT, K_KKT_RED_ITERS, K_MONO_INIT, K_KAPPA_EPS, K_KAPPA_MU,
 K_THETA_MU, K_D0, K_DMIN, K_DMAX, K_KMINUS, K_KPLUS, K_KPLUS_FIRST) = range(27)
K_SIZE = 27
#: what main_iteration returns first: go on, optimal, the line search failed, no positive
#: definite shift of the Newton matrix
IT_CONTINUE, IT_OPTIMAL, IT_LINE_SEARCH, IT_INERTIA = range(4)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _kkt_into(fs, y, zl, zu, sl, su, r, s, hasl, hasu, m, rd_max, kc):  # pragma: no cover
    """ipm.kkt_errors into fs."""
    sy, sz, mrs, e_prim, theta, mc, scm, _, nb = row_stats(y, zl, zu, sl, su, r, s, hasl,
                                                           hasu, fs[F_MU])
    avg = scm / max(1, nb)
    sd = max(kc[K_S_MAX], (sy + sz) / max(1, m + nb)) / kc[K_S_MAX]
    sc = max(kc[K_S_MAX], sz / max(1, nb)) / kc[K_S_MAX]
    e_dual = max(rd_max, mrs) / sd
    e_comp = mc / sc
    fs[F_DUAL] = e_dual
    fs[F_PRIMAL] = e_prim
    fs[F_COMP] = e_comp
    fs[F_TOTAL] = max(max(e_dual, e_prim), e_comp)
    fs[F_THETA] = theta
    fs[F_AVG] = avg
    fs[F_SC] = sc


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _reset_filter(fs, st_, filt):  # pragma: no cover - compiled
    filt[0, 0] = fs[F_THETA_MAX]
    filt[0, 1] = -np.inf
    st_[S_NFILT] = 1


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _update_barrier(fs, st_, refs, filt, y, zl, zu, sl, su, r, s, hasl, hasu, acc_tol,
                    kc):  # pragma: no cover - compiled
    """ipm.update_barrier."""
    if fs[F_MU_MAX] < 0:
        fs[F_MU_MAX] = 1e3 * max(fs[F_AVG], fs[F_MU])
    E0 = fs[F_TOTAL]
    if st_[S_FREE]:
        if st_[S_NREFS] >= kc[K_KKT_RED_ITERS]:
            dropped = False
            for k in range(st_[S_NREFS]):
                if E0 <= kc[K_KKT_RED_FACT] * refs[k]:
                    dropped = True
                    break
            if not dropped:
                st_[S_FREE] = 0
                fs[F_SWITCH] = E0
                fs[F_MU] = min(max(kc[K_MONO_INIT] * fs[F_AVG], fs[F_MU_MIN]), fs[F_MU_MAX])
                _reset_filter(fs, st_, filt)
    elif E0 <= kc[K_KKT_RED_FACT] * fs[F_SWITCH] and fs[F_MU] <= kc[K_KAPPA_EPS] * fs[F_AVG] \
            and E0 > acc_tol:
        st_[S_FREE] = 1
        st_[S_NREFS] = 0
    if not st_[S_FREE]:
        while fs[F_MU] > fs[F_MU_MIN]:
            mcm = row_stats(y, zl, zu, sl, su, r, s, hasl, hasu, fs[F_MU])[7]
            if max(max(fs[F_DUAL], fs[F_PRIMAL]), mcm / fs[F_SC]) > kc[K_KAPPA_EPS] * fs[F_MU]:
                break
            mu = fs[F_MU]
            fs[F_MU] = max(fs[F_MU_MIN], min(kc[K_KAPPA_MU] * mu, mu ** kc[K_THETA_MU]))
            _reset_filter(fs, st_, filt)


# The rows of nonlinear springs with closed-form laws (MainNLP's spring methods, the same
# steps): ``sp`` = (C, sq, idx, W of the spring rows' inner forms and families; the laws'
# slot, law, par, fam_pair, zcode, zpar (core.spring_kernels); the linear rows' indices
# among all rows; the spring rows' (E, F); which of those are free; whether any is).  A
# robot with linear springs passes None, which numba prunes at compile time (its
# main_iteration is compiled without the spring rows' code, which is large).
@njit(cache=True, error_model="numpy", fastmath=_FAST)
def no_state():  # pragma: no cover - compiled
    """The spring rows' state of a point not evaluated (or of an NLP without them): empty
    (h, z), see :func:`_values`."""
    return np.zeros((5, 0, 0)), np.zeros((3, 0, 0))


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _values(colE, SE, colG, SG, wG, C, sq, x, m, sp):  # pragma: no cover - compiled
    """main_values, with the spring rows (MainNLP.values); and their state at x: h's and
    the w0 functions' jets, which :func:`_linearize`
    takes over when x is accepted (no_state() without spring rows)."""
    if sp is None:
        ok, r, X, bg, f = main_values(colE, SE, colG, SG, wG, C, sq, x, m)
        return ok, r, X, bg, f, no_state()
    Cs, sqs, idx, W, slot, law, par, fam_pair, zcode, zpar, lin_rows, spring_rows, free, \
        any_free = sp
    ok, r_lin, X, bg, f = main_values(colE, SE, colG, SG, wG, C, sq, x, lin_rows.size)
    r = np.empty(m)
    if not ok:
        return False, r, X, bg, f, no_state()
    for i in range(lin_rows.size):
        r[lin_rows[i]] = r_lin[i]
    P, Fi = X.shape[0], Cs.shape[1]
    inner = np.empty(P * Fi)
    family_values(Cs, sqs, X, inner)
    iv = inner.reshape(P, Fi)
    sv, h, z = law_values_jets(iv, idx, W, slot, law, par, fam_pair, zcode, zpar)
    finite = True
    for e in range(P):
        for j in range(spring_rows.shape[1]):
            v = sv[e, j]
            if not np.isfinite(v):
                finite = False
            r[spring_rows[e, j]] = 0.0 if any_free and free[e, j] else v
    return finite, r, X, bg, f, (h, z)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _linearize(colE, SE, colG, SG, wG, C, sq, X, bg, y, n, sp, ss):  # pragma: no cover
    """linearize, with the spring rows (MainNLP.linearize): the gradients of all rows, gf,
    the Gauss terms' second derivatives, the dual residual and its largest magnitude; for
    the band the linear rows' gradients, the spring rows' and spring_parts' pieces (empty
    without spring rows).  ``ss``: the spring rows' state at X from :func:`_values` (the
    accepted trial's), or no_state() (computed here)."""
    E = X.shape[0]
    if sp is None:
        gr, gf, gh, rd, mx = linearize(colE, SE, colG, SG, wG, C, sq, X, bg, y, n)
        return (gr, gf, gh, rd, mx, gr, np.zeros((E, 0, 4)), np.zeros((E, 0, 4)),
                np.zeros((E, 0, 4, 4)), np.zeros((E, 0, 7)))
    Cs, sqs, idx, W, slot, law, par, fam_pair, zcode, zpar, lin_rows, spring_rows, free, \
        any_free = sp
    gr_lin, gf, gh, _, _ = linearize(colE, SE, colG, SG, wG, C, sq, X, bg,
                                     np.zeros(lin_rows.size), n)
    h, z = ss
    if h.shape[1] != E:
        Fi = Cs.shape[1]
        inner = np.empty(E * Fi)
        family_values(Cs, sqs, X, inner)
        h, z = law_jets(inner.reshape(E, Fi), slot, law, par, fam_pair, zcode, zpar)
    _, g, iG, iH, coef = spring_parts(Cs, sqs, idx, W, h, z, X)
    R, F = gr_lin.shape[1], g.shape[1]
    if any_free:
        for e in range(E):
            for j in range(F):
                if free[e, j]:
                    for i in range(4):
                        g[e, j, i] = 0.0
    gr = np.empty((E, R + F, 4))
    for e in range(E):
        for j in range(R):
            for i in range(4):
                gr[e, j, i] = gr_lin[e, j, i]
        for j in range(F):
            for i in range(4):
                gr[e, R + j, i] = g[e, j, i]
    rd = gf + jt_vec(colE, SE, colG, SG, gr, y, E, n)
    mx = 0.0
    for k in range(n):
        mx = max(mx, abs(rd[k]))
    return gr, gf, gh, rd, mx, gr_lin, g, iG, iH, coef


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _band(colE, SE, colG, SG, C, sq, X, bg, gr, r, y, sig, gh, n, sp, gr_lin, g, iG, iH,
          coef):  # pragma: no cover - compiled
    """assemble, with the spring rows (MainNLP.band)."""
    if sp is None:
        return assemble(colE, SE, colG, SG, C, sq, X, bg, gr, r, y, sig, gh, n)
    Cs, sqs, idx, W, slot, law, par, fam_pair, zcode, zpar, lin_rows, spring_rows, free, \
        any_free = sp
    nl = lin_rows.size
    r_lin, y_lin, s_lin = np.empty(nl), np.empty(nl), np.empty(nl)
    for i in range(nl):
        k = lin_rows[i]
        r_lin[i], y_lin[i], s_lin[i] = r[k], y[k], sig[k]
    ab = assemble(colE, SE, colG, SG, C, sq, X, bg, gr_lin, r_lin, y_lin, s_lin, gh, n)
    E, F = spring_rows.shape[0], spring_rows.shape[1]
    ys, ss = np.empty((E, F)), np.empty((E, F))
    for e in range(E):
        for j in range(F):
            k = spring_rows[e, j]
            ys[e, j] = 0.0 if any_free and free[e, j] else y[k]
            ss[e, j] = sig[k]
    A = spring_blocks(ys, ss, idx, g, iG, iH, coef)
    return add_point_blocks(colE, SE, A, ab)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _trial(colE, SE, colG, SG, wG, C, sq, m, sp, hasl, hasu, onlyl, onlyu, x, s, sl, su, fs,
           st_, filt, theta, phi, gphi_d, alpha, dx, ds, alpha_ref, kc):  # pragma: no cover
    """ipm.trial: (verdict, whether b > 0 there, x, rows, states, Gauss b, the spring rows'
    state, f, theta, logsum, dampsum) of the trial point x + alpha dx."""
    xt = x + alpha * dx
    ok_b, rt, Xt, bgt, ft, sst = _values(colE, SE, colG, SG, wG, C, sq, xt, m, sp)
    if not ok_b:
        return 0, False, xt, rt, Xt, bgt, sst, ft, 0.0, 0.0, 0.0
    ok, tht, lg, dp = row_trial(rt, s, ds, alpha, sl, su, hasl, hasu, onlyl, onlyu)
    mu = fs[F_MU]
    pht = ft - mu * lg + kc[K_KAPPA_D] * mu * dp
    verdict = 0
    if ok and np.isfinite(pht) and tht <= fs[F_THETA_MAX]:
        in_filter = True
        for k in range(st_[S_NFILT]):
            if not (tht < filt[k, 0] or pht < filt[k, 1]):
                in_filter = False
                break
        if in_filter:
            if theta <= fs[F_THETA_MIN] and gphi_d < 0 and \
                    alpha_ref * (-gphi_d) ** kc[K_S_PHI] > kc[K_DELTA_SW] * theta ** kc[K_S_THETA]:
                verdict = 2 if pht <= phi + kc[K_ETA_PHI] * alpha_ref * gphi_d else 0
            elif tht <= (1 - kc[K_GAMMA_THETA]) * theta or pht <= phi - kc[K_GAMMA_PHI] * theta:
                verdict = 1
    return verdict, True, xt, rt, Xt, bgt, sst, ft, tht, lg, dp


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _direction(colE, SE, colG, SG, E, gr, cb, gf, sig, rp, il, iu, onlyl, onlyu, sl, su, zl,
               zu, hasl, hasu, fs, st_, filt, total, kc):  # pragma: no cover - compiled
    """(dx, J dx): in free mode from Mehrotra's probe, which sets mu (ipm.probe_mu,
    ipm._free_step), else the monotone mode's Newton step (ipm.direction)."""
    kd = kc[K_KAPPA_D]
    if not st_[S_FREE]:
        return newton_step(colE, SE, colG, SG, gr, cb, gf, sig, rp, il, iu, onlyl, onlyu,
                           fs[F_MU], kd, E)
    dx0, dx1, j0, j1 = newton_pair(colE, SE, colG, SG, gr, cb, gf, sig, rp, il, iu, onlyl,
                                   onlyu, kd, E)
    mu_aff = affine_mu(j0, rp, sl, su, il, iu, zl, zu, hasl, hasu)
    avg = fs[F_AVG]
    sigma = min(kc[K_SIGMA_MAX], (max(mu_aff, 0.0) / avg) ** 3.0) if avg > 0 else 0.0
    mu_new = max(sigma * avg, kc[K_MU_SAFE] * min(avg, total))
    mu_new = min(max(mu_new, fs[F_MU_MIN]), fs[F_MU_MAX])
    if mu_new != fs[F_MU]:
        _reset_filter(fs, st_, filt)
    fs[F_MU] = mu_new
    return combine(dx0, dx1, mu_new), combine(j0, j1, mu_new)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _soc(colE, SE, colG, SG, wG, C, sq, m, E, sp, hasl, hasu, onlyl, onlyu, x, s, sl, su, y,
         zl, zu, gr, cb, gf, sig, rp, il, iu, tau, fs, st_, filt, theta, phi, gphi_d, alpha,
         ds, rt, kc):  # pragma: no cover - compiled
    """ipm.second_order_correction after the rejected first trial (rows rt) of step length
    alpha: (verdict, the accepted point's x, rows, states, Gauss b, spring rows' state, f,
    theta, logsum, dampsum, the corrected step's ds, dy, dzl, dzu, a_z, a_max); verdict 0
    and the inputs where no correction is accepted."""
    mu, kd = fs[F_MU], kc[K_KAPPA_D]
    rp_soc = alpha * rp + (rt - (s + alpha * ds))
    th_prev = theta
    for _ in range(int(kc[K_MAX_SOC])):
        dxc, jdcc = newton_step(colE, SE, colG, SG, gr, cb, gf, sig, rp_soc, il, iu, onlyl,
                                onlyu, mu, kd, E)
        dsc, dyc, dzlc, dzuc, amc, azc, _ = row_recover(jdcc, rp_soc, sig, y, sl, su, il, iu,
                                                        zl, zu, hasl, hasu, onlyl, onlyu, mu,
                                                        kd, tau)
        v, hc, xc, rc, Xc, bgc, ssc, fc, thc, lgc, dpc = _trial(
            colE, SE, colG, SG, wG, C, sq, m, sp, hasl, hasu, onlyl, onlyu, x, s, sl, su, fs,
            st_, filt, theta, phi, gphi_d, amc, dxc, dsc, alpha, kc)
        if v:
            return (v, xc, rc, Xc, bgc, ssc, fc, thc, lgc, dpc, dsc, dyc, dzlc, dzuc, azc,
                    amc)
        if not hc or thc > kc[K_KAPPA_SOC] * th_prev:
            break
        th_prev = thc
        rp_soc = amc * rp_soc + (rc - (s + amc * dsc))
    return (0, x, rt, np.empty((0, 4)), np.empty(0), no_state(), 0.0, 0.0, 0.0, 0.0, ds, ds,
            ds, ds, 0.0, 0.0)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _line_search(colE, SE, colG, SG, wG, C, sq, m, E, sp, hasl, hasu, onlyl, onlyu, x, r, X,
                 bg, ss, s, sl, su, y, zl, zu, gr, cb, gf, sig, rp, il, iu, tau, dx, ds, dy,
                 dzl, dzu, a_max, a_z, gbar, fs, st_, filt, kc):  # pragma: no cover
    """ipm.filter_line_search: backtracking from a_max by halves, the second-order
    correction at the first trial; (verdict, the accepted point's x, rows, states, Gauss b,
    spring rows' state, f, logsum, dampsum, the step taken: ds, dy, dzl, dzu, a_z, a_max,
    its length alpha),
    verdict 0 when the search failed; a filter entry for a filter-type acceptance."""
    mu, kd, theta = fs[F_MU], kc[K_KAPPA_D], fs[F_THETA]
    phi = fs[F_F] - mu * fs[F_LOGSUM] + kd * mu * fs[F_DAMPSUM]
    gphi_d = np.dot(gf, dx) + gbar
    a_min = kc[K_GAMMA_THETA]
    if gphi_d < 0:
        a_min = min(a_min, kc[K_GAMMA_PHI] * theta / -gphi_d)
        if theta <= fs[F_THETA_MIN]:
            a_min = min(a_min, kc[K_DELTA_SW] * theta ** kc[K_S_THETA]
                        / (-gphi_d) ** kc[K_S_PHI])
    a_min *= kc[K_GAMMA_ALPHA]
    alpha = a_max
    verdict = 0
    first = True
    xt, rt, Xt, bgt, sst = x, r, X, bg, ss
    ft = 0.0; lg = 0.0; dp = 0.0
    while alpha >= a_min:
        verdict, has, xt, rt, Xt, bgt, sst, ft, tht, lg, dp = _trial(
            colE, SE, colG, SG, wG, C, sq, m, sp, hasl, hasu, onlyl, onlyu, x, s, sl, su,
            fs, st_, filt, theta, phi, gphi_d, alpha, dx, ds, alpha, kc)
        if verdict == 0 and first and has and tht >= theta:
            v, xc, rc, Xc, bgc, ssc, fc, _, lgc, dpc, dsc, dyc, dzlc, dzuc, azc, amc = _soc(
                colE, SE, colG, SG, wG, C, sq, m, E, sp, hasl, hasu, onlyl, onlyu, x, s, sl,
                su, y, zl, zu, gr, cb, gf, sig, rp, il, iu, tau, fs, st_, filt, theta, phi,
                gphi_d, alpha, ds, rt, kc)
            if v:
                verdict = v
                xt, rt, Xt, bgt, sst, ft, lg, dp = xc, rc, Xc, bgc, ssc, fc, lgc, dpc
                ds, dy, dzl, dzu, a_z = dsc, dyc, dzlc, dzuc, azc
                alpha = a_max = amc
        first = False
        if verdict:
            break
        alpha *= 0.5
    if verdict == 1:
        k = st_[S_NFILT]
        filt[k, 0] = (1 - kc[K_GAMMA_THETA]) * theta
        filt[k, 1] = phi - kc[K_GAMMA_PHI] * theta
        st_[S_NFILT] = k + 1
    return verdict, xt, rt, Xt, bgt, sst, ft, lg, dp, ds, dy, dzl, dzu, a_z, a_max, alpha


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _accept(s, sl, su, y, zl, zu, ds, dy, dzl, dzu, a_z, a_max, alpha, verdict, ft, lg, dp,
            hasl, hasu, fs, st_, refs, total, kc):  # pragma: no cover - compiled
    """ipm.accept, and the free mode's record of the iteration's KKT error."""
    fs[F_F] = ft
    fs[F_LOGSUM] = lg
    fs[F_DAMPSUM] = dp
    fs[F_ALPHA] = alpha
    fs[F_AMAX] = a_max
    fs[F_AZ] = a_z
    st_[S_VERDICT] = verdict
    row_accept(s, ds, alpha, y, dy, zl, dzl, zu, dzu, a_z, hasl, hasu, fs[F_MU],
               kc[K_KAPPA_SIGMA], sl, su)
    if st_[S_FREE]:
        k = st_[S_NREFS]
        if k < refs.size:
            refs[k] = total
            st_[S_NREFS] = k + 1
        else:
            for i in range(refs.size - 1):
                refs[i] = refs[i + 1]
            refs[refs.size - 1] = total


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def main_iteration(colE, SE, colG, SG, wG, C, sq, n, E, m, sp, hasl, hasu, onlyl, onlyu, x,
                   r, X, bg, ss, s, sl, su, y, zl, zu, fs, st_, refs, filt, tol, acc_tol,
                   acc_iter, kc):  # pragma: no cover - compiled
    """One iteration (see above): (outcome IT_*, x, rows, point states, Gauss b, the spring
    rows' state) with the iterate's arrays s, sl, su, y, zl, zu updated in place and its
    scalars in fs; at IT_OPTIMAL and IT_LINE_SEARCH the iterate is the one this call began
    with (its KKT errors in fs).  ``ss``: the spring rows' state at x (:func:`_values`'s,
    of the trial accepted by the iteration before; no_state() at the first)."""
    gr, gf, gh, rd, rd_max, gr_lin, g, iG, iH, coef = _linearize(
        colE, SE, colG, SG, wG, C, sq, X, bg, y, n, sp, ss)
    rp = r - s
    _kkt_into(fs, y, zl, zu, sl, su, r, s, hasl, hasu, m, rd_max, kc)
    total = fs[F_TOTAL]
    st_[S_ACC] = st_[S_ACC] + 1 if total <= acc_tol else 0
    if total <= tol or st_[S_ACC] >= acc_iter:
        return IT_OPTIMAL, x, r, X, bg, ss
    _update_barrier(fs, st_, refs, filt, y, zl, zu, sl, su, r, s, hasl, hasu, acc_tol, kc)
    sig, il, iu = row_sigma(zl, zu, sl, su, hasl, hasu)
    ab = _band(colE, SE, colG, SG, C, sq, X, bg, gr, r, y, sig, gh, n, sp, gr_lin, g, iG, iH,
               coef)
    cb, delta, ok = band_factor(ab, fs[F_DELTA_LAST], kc[K_D0], kc[K_DMIN], kc[K_DMAX],
                                kc[K_KMINUS], kc[K_KPLUS], kc[K_KPLUS_FIRST])
    if not ok:
        return IT_INERTIA, x, r, X, bg, ss
    fs[F_DELTA] = delta
    if delta != 0.0:
        fs[F_DELTA_LAST] = delta
    dx, jdc = _direction(colE, SE, colG, SG, E, gr, cb, gf, sig, rp, il, iu, onlyl, onlyu, sl,
                         su, zl, zu, hasl, hasu, fs, st_, filt, total, kc)
    mu = fs[F_MU]
    tau = max(kc[K_TAU_MIN], 1.0 - mu)
    ds, dy, dzl, dzu, a_max, a_z, gbar = row_recover(jdc, rp, sig, y, sl, su, il, iu, zl, zu,
                                                     hasl, hasu, onlyl, onlyu, mu,
                                                     kc[K_KAPPA_D], tau)
    verdict, xt, rt, Xt, bgt, sst, ft, lg, dp, ds, dy, dzl, dzu, a_z, a_max, alpha = \
        _line_search(colE, SE, colG, SG, wG, C, sq, m, E, sp, hasl, hasu, onlyl, onlyu, x, r,
                     X, bg, ss, s, sl, su, y, zl, zu, gr, cb, gf, sig, rp, il, iu, tau, dx, ds,
                     dy, dzl, dzu, a_max, a_z, gbar, fs, st_, filt, kc)
    if not verdict:
        return IT_LINE_SEARCH, x, r, X, bg, ss
    _accept(s, sl, su, y, zl, zu, ds, dy, dzl, dzu, a_z, a_max, alpha, verdict, ft, lg, dp,
            hasl, hasu, fs, st_, refs, total, kc)
    return IT_CONTINUE, xt, rt, Xt, bgt, sst
