"""Compiled B-spline bands of :mod:`flextopp.transcription.quartic`: de Boor's recurrence and
the derivative bands of :func:`~flextopp.transcription.quartic.spline_bands`, one pass over
the points instead of ~40 NumPy operations on all of them per derivative level (a re-plan
builds the structure of a grid of its own every time: its bands took 3.5 ms of a 28 ms
panda-sea re-plan, docs/method.md §12).  The same operations in the same order as the
vectorised code they replace (kept in their docstrings), strict IEEE arithmetic (no
fast-math flags), so the same numbers to the last bit: tests/test_layers.py compares them
with SciPy's ``BSpline.design_matrix`` and with the sparse products of the recurrence.  A
module of its own, loaded on the first solve (numba's on-disk cache), not by
``import flextopp``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["design_band", "derivative_bands"]


@njit(cache=True, error_model="numpy", inline="always")
def _span(t, n, k, last, x):  # pragma: no cover - compiled
    """The interval t[i] <= x < t[i + 1] with k <= i <= n - 1, at most ``last`` (the last
    non-empty one): NumPy's searchsorted(t, x, side="right") - 1, clipped."""
    lo, hi = 0, t.size                       # first index with t[index] > x
    while lo < hi:
        mid = (lo + hi) // 2
        if t[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    i = lo - 1
    if i < k:
        i = k
    if i > n - 1:
        i = n - 1
    if i > last:
        i = last
    return i


@njit(cache=True, error_model="numpy", inline="always")
def _last_span(t, n, k):  # pragma: no cover - compiled
    """k + the index of the last non-empty interval of t[k:n + 1] (k when none is)."""
    for r in range(n - k, -1, -1):
        if t[k + r] < t[n]:
            return k + r
    return k


@njit(cache=True, error_model="numpy", inline="always")
def _de_boor(t, k, i, x, h, hh):  # pragma: no cover - compiled
    """h[:k + 1]: the k + 1 non-zero degree-k B-splines at x in the span i, in the order of
    SciPy's evaluate_all_bspl (hh: scratch)."""
    for q in range(k + 1):
        h[q] = 0.0
    h[0] = 1.0
    for j in range(1, k + 1):
        for q in range(j):
            hh[q] = h[q]
        h[0] = 0.0
        for nn in range(1, j + 1):
            xb = t[i + nn]
            xa = t[i + nn - j]
            w = 0.0 if xb == xa else hh[nn - 1] / (xb - xa)
            h[nn - 1] += w * (xb - x)
            h[nn] = w * (x - xa)


@njit(cache=True, error_model="numpy")
def design_band(x, t, k):  # pragma: no cover - compiled
    """(first, h): the k + 1 non-zero degree-k B-splines on the knots t at each point x,
    h[p, q] the one of index first[p] + q."""
    n = t.size - k - 1
    last = _last_span(t, n, k)
    m = x.size
    first = np.empty(m, dtype=np.int64)
    h = np.zeros((m, k + 1))
    hh = np.zeros(k + 1)
    row = np.zeros(k + 1)
    for p in range(m):
        i = _span(t, n, k, last, x[p])
        _de_boor(t, k, i, x[p], row, hh)
        first[p] = i - k
        for q in range(k + 1):
            h[p, q] = row[q]
    return first, h


@njit(cache=True, error_model="numpy")
def derivative_bands(x, t, k, D, dmax):  # pragma: no cover - compiled
    """(first, out, same): out[d, p, :] the k + 1 coefficients of the d-th derivative at
    x[p] of the degree-k spline on the knots t, d = 0..dmax, from the coefficient-difference
    matrices D[d, :n - d, :d + 1] of the recurrence (level d: the degree-(k - d) B-splines
    on t[d:t.size - d]); per point and level the sums in the order of the vectorised code
    (q ascending, then o): out[d, :, q + o] += h[:, q] * D_d[first + q, o].  ``same``:
    every level's span starts at the same coefficient as level 0's."""
    m = x.size
    first = np.empty(m, dtype=np.int64)
    out = np.zeros((dmax + 1, m, k + 1))
    h = np.zeros(k + 1)
    hh = np.zeros(k + 1)
    same = True
    for d in range(dmax + 1):
        tt = t[d:t.size - d]
        kk = k - d
        n = tt.size - kk - 1
        last = _last_span(tt, n, kk)
        for p in range(m):
            i = _span(tt, n, kk, last, x[p])
            _de_boor(tt, kk, i, x[p], h, hh)
            lo = i - kk
            if d == 0:
                first[p] = lo
            elif lo != first[p]:
                same = False
            f = first[p]
            for q in range(kk + 1):
                for o in range(d + 1):
                    out[d, p, q + o] += h[q] * D[d, f + q, o]
    return first, out, same
