"""Paths made of segments joined end to end (:class:`JoinedPath`), and the check that a
junction is C^4 (a motion passes through it without stopping only if the joint path is)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import PathError
from .base import MAX_ORDER, Path, check_s

__all__ = ["JoinedPath", "tangent_lengths", "check_junction", "JUNCTION_REL"]

#: a derivative of order k matches across a junction when the two sides differ by less than
#: this, relative to the largest k-th derivative on the two segments (sampled; with a floor
#: for straight segments whose higher derivatives vanish)
JUNCTION_REL = 1e-6

#: samples per segment for the size of its derivatives
_SAMPLES = 65


def _scale(paths: Sequence[Path], lengths: Sequence[float], k: int) -> float:
    x = np.linspace(0.0, 1.0, _SAMPLES)
    return max(float(np.abs(np.asarray(p(x, k))).max()) / w ** k
               for p, w in zip(paths, lengths))


def check_junction(a: Path, b: Path, la: float, lb: float, index: int,
                   s: float | None = None) -> None:
    """Raise :class:`PathError` unless q and its first four derivatives, in the joined
    coordinate (segment lengths ``la``, ``lb``), agree at the end of ``a`` and the start of
    ``b``; the error names the junction, the derivative order, the joint and the mismatch."""
    first = _scale([a, b], [la, lb], 1)
    where = f"junction {index}" + (f" (s = {s:.6g})" if s is not None else "")
    for k in range(MAX_ORDER + 1):
        va = np.asarray(a(np.array([1.0]), k), dtype=float)[0] / la ** k
        vb = np.asarray(b(np.array([0.0]), k), dtype=float)[0] / lb ** k
        scale = max(_scale([a, b], [la, lb], k), 1e-6 * first ** k if k else 1.0)
        err = np.abs(va - vb)
        j = int(np.argmax(err))
        if err[j] > JUNCTION_REL * scale:
            what = "position" if k == 0 else f"derivative of order {k}"
            raise PathError("segments", f"{where} between segments {index} and {index + 1}: "
                            f"the {what} does not match ({va[j]:.6g} at the end of segment "
                            f"{index}, {vb[j]:.6g} at the start of segment {index + 1}); a "
                            f"pass needs a C^4 joint path there: make it so, or stop at "
                            f"that junction", joint=j, value=float(err[j]))


def tangent_lengths(paths: Sequence[Path]) -> list[float]:
    """Lengths of the segments in a joined coordinate that make q' continuous where the
    tangents are parallel: l_{i+1} / l_i = |q_{i+1}'(0)| / |q_i'(1)|, from l_0 = 1."""
    out = [1.0]
    for a, b in zip(paths[:-1], paths[1:]):
        ta = float(np.linalg.norm(np.asarray(a(np.array([1.0]), 1))[0]))
        tb = float(np.linalg.norm(np.asarray(b(np.array([0.0]), 1))[0]))
        if ta <= 0 or tb <= 0:
            raise PathError("segments", "a segment's tangent vanishes at a junction",
                            value=(ta, tb))
        out.append(out[-1] * tb / ta)
    return out


class JoinedPath:
    """Segments q_i(sigma), sigma in [0, 1], joined into one path s in [0, 1]: segment i
    covers s in [S_i, S_{i+1}] with S_{i+1} - S_i = l_i / sum(l) (``lengths``, default
    :func:`tangent_lengths`), sigma = (s - S_i) / (S_{i+1} - S_i).  ``check=True`` checks
    every junction for C^4 continuity (:func:`check_junction`)."""

    def __init__(self, segments: Sequence[Path], lengths: Sequence[float] | None = None, *,
                 check: bool = True) -> None:
        segs = list(segments)
        if len(segs) < 1:
            raise PathError("segments", "expected at least one segment", value=len(segs))
        n = segs[0].n
        for i, p in enumerate(segs):
            if not isinstance(p, Path):
                raise PathError(f"segments[{i}]", "not a path (n, __call__(s, order))",
                                value=type(p).__name__)
            if p.n != n:
                raise PathError(f"segments[{i}]", f"segment has {p.n} joints, the first has "
                                f"{n}", value=p.n)
        lens = tangent_lengths(segs) if lengths is None else [float(x) for x in lengths]
        if len(lens) != len(segs) or not all(np.isfinite(x) and x > 0 for x in lens):
            raise PathError("lengths", "expected one positive length per segment",
                            value=list(lengths) if lengths is not None else None)
        total = sum(lens)
        self.segments = segs
        self.widths = np.array(lens) / total
        self.knots = np.concatenate([[0.0], np.cumsum(self.widths)])
        self.knots[-1] = 1.0
        if check:
            for i in range(len(segs) - 1):
                check_junction(segs[i], segs[i + 1], self.widths[i], self.widths[i + 1], i,
                               float(self.knots[i + 1]))

    @property
    def n(self) -> int:
        return int(self.segments[0].n)

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        s = check_s(s, order)
        i = np.clip(np.searchsorted(self.knots, s, side="right") - 1, 0, len(self.segments) - 1)
        out = np.empty((s.size, self.n))
        for k, seg in enumerate(self.segments):
            m = i == k
            if m.any():
                w = self.widths[k]
                sigma = np.clip((s[m] - self.knots[k]) / w, 0.0, 1.0)
                out[m] = np.asarray(seg(sigma, order), dtype=float) / w ** order
        return out
