"""Stage 2 of the pipeline: the geometric path q(s), s in [0, 1].

Any object that follows :class:`Path` works: it has ``n`` (number of joints) and
``__call__(s, order)`` returning the ``order``-th s-derivative of q at the points ``s``
as an array of shape ``(len(s), n)``, for ``order`` in 0..4.  The planners need q'''' to
be continuous (it enters the motor torque), so splines are of degree >= 5.
"""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from ..errors import PathError

__all__ = ["Path", "check_s", "evaluate_jet", "as_waypoints", "MAX_ORDER"]

MAX_ORDER = 4


@runtime_checkable
class Path(Protocol):
    """A C^4 path q(s) on s in [0, 1]."""

    @property
    def n(self) -> int:  # pragma: no cover - protocol
        """Number of joints."""
        ...

    def __call__(self, s: np.ndarray, order: int = 0, /) -> np.ndarray:  # pragma: no cover
        ...


def check_s(s: np.ndarray | Sequence[float] | float, order: int = 0) -> np.ndarray:
    """Validate path coordinates and derivative order; returns a 1-D float array."""
    arr = np.atleast_1d(np.asarray(s, dtype=float))
    if arr.ndim != 1:
        raise PathError("s", "expected a 1-D array of path coordinates", value=arr.shape)
    if order not in range(MAX_ORDER + 1):
        raise PathError("order", f"derivative order must be 0..{MAX_ORDER}", value=order)
    if arr.size == 0:
        return arr.copy()
    lo, hi = float(arr.min()), float(arr.max())     # (NaN: both NaN, caught below)
    if 0.0 <= lo and hi <= 1.0:
        return arr.copy()           # (the common case: two reductions, no clip)
    if not np.all(np.isfinite(arr)):
        raise PathError("s", "path coordinate is not finite",
                        value=float(arr[~np.isfinite(arr)][0]))
    tol = 1e-12  # round-off of grids built as j / N
    bad = (arr < -tol) | (arr > 1 + tol)
    if np.any(bad):
        raise PathError("s", "path coordinate outside [0, 1]", value=float(arr[bad][0]))
    return np.clip(arr, 0.0, 1.0)


def evaluate_jet(path: Path, s: np.ndarray) -> np.ndarray:
    """q and its first four s-derivatives, shape (5, len(s), n) (from the path's own
    ``jet(s)`` when it has one: a composed path evaluates its parts once for all orders)."""
    jet = getattr(path, "jet", None)
    out = (np.asarray(jet(s), dtype=float) if callable(jet) else
           np.stack([np.asarray(path(s, k), dtype=float) for k in range(MAX_ORDER + 1)]))
    if out.shape[1:] != (len(s), path.n):
        raise PathError("path", f"path returned shape {out.shape[1:]}, expected "
                        f"{(len(s), path.n)}")
    if not np.all(np.isfinite(out)):
        raise PathError("path", "path returned non-finite values")
    return out


def as_waypoints(field: str, waypoints: np.ndarray | Sequence[Sequence[float]],
                  n: int | None) -> np.ndarray:
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2:
        raise PathError(field, "expected a 2-D array (points x joints)", value=w.shape)
    if n is not None and w.shape[1] != n:
        raise PathError(field, f"expected {n} columns (one per joint), got {w.shape[1]}",
                        value=w.shape)
    bad = np.argwhere(~np.isfinite(w))
    if bad.size:
        i, j = bad[0]
        raise PathError(field, f"waypoint {i} is not finite", joint=int(j), value=float(w[i, j]))
    return w

