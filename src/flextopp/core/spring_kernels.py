"""Compiled evaluation of the rows of nonlinear springs whose laws have closed forms
(:class:`~flextopp.core.elastic.ClosedForms`: linear and sinh inverses, a sinh pair's
motor torques and holding terms): the same formulas as
:meth:`SpringRows.inverse_jets <flextopp.core.elastic.SpringRows.inverse_jets>`,
:meth:`~flextopp.core.elastic.SpringRows.zeroth_jets` and
:meth:`~flextopp.core.elastic.SpringRows.values_from_inner` (and
:meth:`SinhSpring.jet <flextopp.model.springs.SinhSpring.jet>`,
:meth:`AntagonisticPair.motor_jet_from <flextopp.model.pairs.AntagonisticPair.motor_jet_from>`,
:meth:`PairHolding.jet_from <flextopp.model.pairs.PairHolding.jet_from>`), in one pass over
the points instead of a few dozen NumPy operations on a few hundred numbers each (which
took most of an iteration's time on qbmove-2dof: docs/method.md §9).  A module of its own:
only a robot with such springs loads its compiled code (:class:`~flextopp.core.elastic.
SpringRows` calls it on first use; the banded solver's compiled iteration,
:func:`flextopp.solvers._banded_kernels.main_iteration`, calls :func:`jets` and
:func:`values` itself).  No fast-math flags: the numbers are NumPy's to a few ulps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .elastic import LAW_LINEAR, ZEROTH_H, ZEROTH_MOTOR_SINH, ClosedForms

__all__ = ["CompiledSprings", "jets", "values", "values_jets"]


@njit(cache=True, error_model="numpy", inline="always")
def _inverse_jet(law, g, a, t, order, out, q):  # pragma: no cover - compiled
    """h and its derivatives up to ``order`` at t into out[:order + 1] (the rest 0):
    t / g (LAW_LINEAR, g = K), else asinh(t / g) / a and with r = sqrt(g^2 + t^2)
    h1 = 1 / (a r), h2 = -t / (a r^3), h3 = (2 t^2 - g^2) / (a r^5),
    h4 = (9 g^2 t - 6 t^3) / (a r^7)."""
    for k in range(5):
        out[q, k] = 0.0
    if law == LAW_LINEAR:
        out[q, 0] = t / g
        if order >= 1:
            out[q, 1] = 1.0 / g
        return
    r = math.hypot(g, t)
    # asinh(t / g) with r = sqrt(g^2 + t^2) shared with h1: sign(t) log((|t| + r) / g)
    # where |t| > g, sign(t) log1p(|t| / g + t^2 / (g (g + r))) below (no cancellation in
    # either, no overflow of t^2)
    at = abs(t)
    if at > g:
        v = math.log((at + r) / g)
    else:
        x = at / g
        v = math.log1p(x + x * (at / (g + r)))
    out[q, 0] = math.copysign(v, t) / a
    if order == 0:
        return
    w = 1.0 / (a * r)
    ir2 = 1.0 / (r * r)
    out[q, 1] = w
    if order >= 2:
        out[q, 2] = -t * w * ir2
    if order >= 3:
        out[q, 3] = (2.0 * t * t - g * g) * w * ir2 * ir2
    if order >= 4:
        out[q, 4] = (9.0 * g * g * t - 6.0 * t * t * t) * w * (ir2 * ir2 * ir2)


@njit(cache=True, error_model="numpy", inline="always")
def _sinh_cosh(y):  # pragma: no cover - compiled
    """(sinh y, cosh y) from one exponential; sinh by expm1 where |y| < 1 (no
    cancellation: a relative error of a few ulps everywhere), math's own where exp(|y|)
    would overflow (|y| > 700; sinh and cosh reach 1.8e308 at 710.5)."""
    ay = abs(y)
    if ay < 1.0:
        e = math.expm1(y)
        return 0.5 * e * (1.0 + 1.0 / (1.0 + e)), 0.5 * ((1.0 + e) + 1.0 / (1.0 + e))
    if ay > 700.0:
        return math.sinh(y), math.cosh(y)
    e = math.exp(ay)
    return math.copysign(0.5 * (e - 1.0 / e), y), 0.5 * (e + 1.0 / e)


@njit(cache=True, error_model="numpy", inline="always")
def _zeroth(code, k, a, off, h, q, order, out):  # pragma: no cover - compiled
    """The w0 term's function of a family and its E-derivatives up to ``order`` (<= 2)
    from h's jet: h itself, k sinh(a (h + off)) or k cosh(a h)."""
    if code == ZEROTH_H:
        for j in range(order + 1):
            out[j] = h[q, j]
        return
    if code == ZEROTH_MOTOR_SINH:
        sh, ch = _sinh_cosh(a * (h[q, 0] + off))
        d = k * a * ch                                      # phi'
        out[0] = k * sh
        if order >= 1:
            out[1] = d * h[q, 1]
        if order >= 2:
            out[2] = k * a * a * sh * h[q, 1] ** 2 + d * h[q, 2]
        return
    # ZEROTH_HOLDING
    sh, ch = _sinh_cosh(a * h[q, 0])
    out[0] = k * ch
    if order >= 1:
        out[1] = k * a * sh * h[q, 1]
    if order >= 2:
        out[2] = k * a * a * ch * h[q, 1] ** 2 + k * a * sh * h[q, 2]


@njit(cache=True, error_model="numpy", inline="always")
def _pair_jets(inner, p, slot, law, par, order, hp):  # pragma: no cover - compiled
    for q in range(slot.size):
        _inverse_jet(law[q], par[q, 0], par[q, 1], inner[p, slot[q]], order, hp, q)


@njit(cache=True, error_model="numpy", inline="always")
def _jet_arrays(P, F, pairs):  # pragma: no cover - compiled
    """h (5, P, F), z (3, P, F) zeroed, and the scratch jets of the pairs and of one w0
    function."""
    return np.zeros((5, P, F)), np.zeros((3, P, F)), np.zeros((pairs, 5)), np.zeros(3)


@njit(cache=True, error_model="numpy", inline="always")
def _family_jets(zcode, zpar, hp, q, f, p, h, z, zz):  # pragma: no cover - compiled
    """Family f's h (from its pair's jet hp[q]) and w0 function to order 2 at point p into
    h (5, P, F) and z (3, P, F); zz: that function's jet."""
    for k in range(5):
        h[k, p, f] = hp[q, k]
    _zeroth(zcode[f], zpar[f, 0], zpar[f, 1], zpar[f, 2], hp, q, 2, zz)
    for k in range(3):
        z[k, p, f] = zz[k]


@njit(cache=True, error_model="numpy", inline="always")
def _row_value(inner, p, f, idx, W, h1, h2, z0):  # pragma: no cover - compiled
    """Row f's value at point p: base + w0 z(E) + w1 h'(E) L1 + w2 h''(E) L2^2."""
    v = inner[p, idx[f, 0]] + W[p, f, 0] * z0
    if idx[f, 2] >= 0:
        v += W[p, f, 1] * h1 * inner[p, idx[f, 2]]
    if idx[f, 3] >= 0:
        l2 = inner[p, idx[f, 3]]
        v += W[p, f, 2] * h2 * l2 * l2
    return v


@njit(cache=True, error_model="numpy")
def jets(inner, slot, law, par, fam_pair, zcode, zpar):  # pragma: no cover - compiled
    """(h (5, P, F), z (3, P, F)): h to its fourth derivative and the w0 functions to
    their second at each family's E, from the inner forms' values (P, Fi)."""
    P, F = inner.shape[0], fam_pair.size
    h, z, hp, zz = _jet_arrays(P, F, slot.size)
    for p in range(P):
        _pair_jets(inner, p, slot, law, par, 4, hp)
        for f in range(F):
            _family_jets(zcode, zpar, hp, fam_pair[f], f, p, h, z, zz)
    return h, z


@njit(cache=True, error_model="numpy")
def values(inner, idx, W, slot, law, par, fam_pair, zcode, zpar):  # pragma: no cover
    """The rows' values (P, F): base + w0 z(E) + w1 h'(E) L1 + w2 h''(E) L2^2."""
    P, F = inner.shape[0], fam_pair.size
    out = np.empty((P, F))
    hp = np.zeros((slot.size, 5))
    zz = np.zeros(3)
    for p in range(P):
        _pair_jets(inner, p, slot, law, par, 2, hp)
        for f in range(F):
            q = fam_pair[f]
            _zeroth(zcode[f], zpar[f, 0], zpar[f, 1], zpar[f, 2], hp, q, 0, zz)
            out[p, f] = _row_value(inner, p, f, idx, W, hp[q, 1], hp[q, 2], zz[0])
    return out


@njit(cache=True, error_model="numpy")
def values_jets(inner, idx, W, slot, law, par, fam_pair, zcode, zpar):  # pragma: no cover
    """(:func:`values`, and :func:`jets`' h and z) in one pass: the rows' values at a trial
    point of the banded solver's line search, and what the linearisation there needs if
    it is accepted.  A value is :func:`values`' to the bit (h's jet to order 4 has the
    same h, h', h'' as to order 2, the w0 function's to order 2 the same value)."""
    P, F = inner.shape[0], fam_pair.size
    out = np.empty((P, F))
    h, z, hp, zz = _jet_arrays(P, F, slot.size)
    for p in range(P):
        _pair_jets(inner, p, slot, law, par, 4, hp)
        for f in range(F):
            q = fam_pair[f]
            _family_jets(zcode, zpar, hp, q, f, p, h, z, zz)
            out[p, f] = _row_value(inner, p, f, idx, W, hp[q, 1], hp[q, 2], zz[0])
    return out, h, z


class CompiledSprings:
    """:meth:`SpringRows.values_from_inner` and (inverse_jets, zeroth_jets) of one
    :class:`~flextopp.core.elastic.SpringRows` with closed-form laws, compiled."""

    def __init__(self, idx: np.ndarray, weights: np.ndarray, laws: ClosedForms) -> None:
        self.idx = np.ascontiguousarray(idx, dtype=np.int64)
        self.W = np.ascontiguousarray(weights, dtype=float)
        self.laws = laws

    def at(self, points: np.ndarray) -> "CompiledSprings":
        """The same rows at the points ``points`` (indices) alone: a point's values are
        computed from its own numbers only, so they are those of all points' evaluation."""
        return CompiledSprings(self.idx, self.W[points], self.laws)

    def values(self, inner: np.ndarray) -> np.ndarray:
        c = self.laws
        return values(inner, self.idx, self.W, c.slot, c.law, c.par, c.fam_pair, c.zcode,
                      c.zpar)

    def jets(self, inner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.laws
        return jets(inner, c.slot, c.law, c.par, c.fam_pair, c.zcode, c.zpar)
