"""Paths made of segments: one plan of the whole (:func:`plan_segments`).

At each junction the motion either stops (``"stop"``) or passes (``"pass"``).  Segments
joined by passes become one :class:`flextopp.path.segments.JoinedPath` (its junctions are
checked for C^4 continuity of the joint path: a :class:`flextopp.PathError` names the
junction and the derivative order where it fails) and one plan; stops split the whole into
such parts, planned from rest to rest and run one after the other.  The result,
:class:`SegmentedPlan`, samples as one trajectory on one uniform time grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from .core.constraints import Bounds, Method
from .core.elastic import evaluate_any
from .core.path_constraints import Constraint as PathConstraint
from .core.quantities import Quantity
from .errors import InvalidInputError
from .model.robot import Robot
from .options import PlanOptions
from .path import Path, SplinePath
from .path.segments import JoinedPath, tangent_lengths
from .path.states import PathState
from .planner import plan
from .result import Plan, SampledTrajectory, Status
from .trajectory import sampled, signals_at
from .transcription.problem import path_constraints as _path_constraints

__all__ = ["plan_segments", "SegmentedPlan", "JUNCTIONS"]

JUNCTIONS = ("stop", "pass")


@dataclass(frozen=True, eq=False)
class SegmentedPlan:
    """The plans of the parts of a segmented path (split at the stops), run one after the
    other.  ``parts[k]`` covers the segments ``groups[k]``; ``knots`` are the junctions in
    the coordinate s in [0, 1] of the whole, ``part_span[k]`` the part's range of s."""

    parts: tuple[Plan, ...]
    groups: tuple[tuple[int, ...], ...]
    junctions: tuple[str, ...]
    knots: np.ndarray
    part_span: tuple[tuple[float, float], ...]

    @property
    def duration(self) -> float:
        return float(sum(p.duration for p in self.parts))

    @property
    def status(self) -> Status:
        """OPTIMAL when every part is; else the status of the first part that is not."""
        for p in self.parts:
            if p.status is not Status.OPTIMAL:
                return p.status
        return Status.OPTIMAL

    @property
    def ok(self) -> bool:
        return self.status is Status.OPTIMAL

    @property
    def start_times(self) -> np.ndarray:
        """Time at which each part starts."""
        return np.concatenate([[0.0], np.cumsum([p.duration for p in self.parts])[:-1]])

    def sample(self, rate: float = 1000.0) -> SampledTrajectory:
        """The whole motion on one uniform time grid at ``rate`` Hz (last sample at T); s in
        the coordinate of the whole path."""
        if not self.ok:
            raise InvalidInputError("plan", f"segmented plan has no complete trajectory "
                                    f"(status {self.status.value})")
        if not np.isfinite(rate) or rate <= 0:
            raise InvalidInputError("rate", "sampling rate must be positive (Hz)", value=rate)
        T = self.duration
        t = np.arange(0.0, T, 1.0 / rate)
        t = np.append(t, T) if t[-1] < T - 1e-12 else t
        t0 = self.start_times
        k_of = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, len(self.parts) - 1)
        cols: dict[str, list[np.ndarray]] = {}
        s_l, sd_l, sdd_l, q_l = [], [], [], []
        for k, p in enumerate(self.parts):
            m = k_of == k
            if not m.any():
                continue
            assert p.b is not None
            tl = np.clip(t[m] - t0[k], 0.0, p.duration)
            u = p.b.u_of_t(tl)
            vals, pd = signals_at(p.b, p.robot, p.path, u)
            states = p.b.states(u)
            for c in p.constraints:
                vals[c.name] = evaluate_any([c.coefficients(p.robot, pd)], *states)[0]
            b, a1 = states[:2]
            f1, f2 = p.path.phi(u, 1), p.path.phi(u, 2)
            a, e = self.part_span[k]
            L = e - a
            s_l.append(a + L * p.path.phi(u))
            sd_l.append(L * f1 * np.sqrt(np.maximum(b, 0.0)))
            sdd_l.append(L * (f2 * b + f1 * a1 / 2))
            q_l.append(pd.q)
            for key, v in vals.items():
                cols.setdefault(key, []).append(v)
        robot = self.parts[0].robot
        return sampled(robot, t, np.concatenate(s_l), np.concatenate(sd_l),
                       np.concatenate(sdd_l), np.concatenate(q_l),
                       {k: np.concatenate(v) for k, v in cols.items()},
                       constraints={c.name: (tuple(c.labels), c.unit)
                                    for c in self.parts[0].constraints})


def _segment(i: int, seg: object) -> Path:
    if isinstance(seg, Path):
        return seg
    try:
        w = np.asarray(seg, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"segments[{i}]", "expected a path or a list of waypoints",
                                value=type(seg).__name__) from None
    return SplinePath(w)


def _arc_length(p: Path) -> float:
    x = np.linspace(0.0, 1.0, 257)
    v = np.linalg.norm(np.asarray(p(x, 1)), axis=1)
    return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(x)))


def plan_segments(robot: Robot, segments: Sequence[Path | Sequence[Sequence[float]]],
                  bounds: Bounds, method: Method | str = Method.ED, *,
                  junctions: str | Sequence[str] = "stop",
                  extra: Iterable[Quantity | str] = (), options: PlanOptions | None = None,
                  start: PathState | None = None, end: PathState | None = None,
                  constraints: Iterable[PathConstraint] = ()) -> SegmentedPlan:
    """Plan a path given as segments (paths, or waypoint lists splined by
    :class:`flextopp.SplinePath`), with at each junction a stop or a pass (``junctions``:
    one for all, or one per junction).  ``start``/``end``: the boundary states of the whole
    (rest by default).  Segments of a pass are joined with lengths that make q' continuous
    (:func:`flextopp.path.segments.tangent_lengths`), and the junction must be C^4; the
    parts between stops are planned one by one, each from rest to rest at its stops.
    ``constraints``: user and Cartesian constraints for every part
    (:class:`flextopp.Constraint`; a bound tabulated in s is in the coordinate of the
    whole)."""
    segs = [_segment(i, s) for i, s in enumerate(segments)]
    if not segs:
        raise InvalidInputError("segments", "expected at least one segment", value=0)
    nj = len(segs) - 1
    kinds = [junctions] * nj if isinstance(junctions, str) else list(junctions)
    if len(kinds) != nj:
        raise InvalidInputError("junctions", f"expected {nj} junction kinds (one per "
                                f"junction) or one for all", value=list(kinds))
    for i, kd in enumerate(kinds):
        if kd not in JUNCTIONS:
            raise InvalidInputError(f"junctions[{i}]", f"must be one of {JUNCTIONS}",
                                    value=kd)
    for i, p in enumerate(segs):
        if robot.scheduled:
            raise InvalidInputError("robot.spring.preset", "a preset that changes along the "
                                    "path is of one path: plan the joined path with plan()",
                                    value="schedule")
        if p.n != robot.n:
            raise InvalidInputError(f"segments[{i}]", f"segment has {p.n} joints, robot "
                                    f"{robot.name} has {robot.n}", value=p.n)
    for i in range(nj):                        # positions must match at every junction
        qa = np.asarray(segs[i](np.array([1.0]), 0))[0]
        qb = np.asarray(segs[i + 1](np.array([0.0]), 0))[0]
        err = np.abs(qa - qb)
        if err.max() > 1e-9 * max(1.0, float(np.abs(qa).max())):
            j = int(np.argmax(err))
            raise InvalidInputError("segments", f"junction {i}: segment {i + 1} does not "
                                    f"start where segment {i} ends", joint=j,
                                    value=float(err[j]))
    # parts between stops
    groups: list[list[int]] = [[0]]
    for i, kd in enumerate(kinds):
        if kd == "stop":
            groups.append([i + 1])
        else:
            groups[-1].append(i + 1)
    # lengths of the segments in the coordinate of the whole: within a part by the tangents,
    # each part as long as its arc length in joint space
    widths: list[float] = []
    paths: list[Path] = []
    for g in groups:
        members = [segs[i] for i in g]
        lens = tangent_lengths(members)
        arc = sum(_arc_length(m) for m in members)
        widths += [x / sum(lens) * arc for x in lens]
        paths.append(members[0] if len(members) == 1 else
                     JoinedPath(members, lens))
    total = sum(widths)
    knots = np.concatenate([[0.0], np.cumsum(widths) / total])
    knots[-1] = 1.0
    plans, spans = [], []
    checked = bounds.validated(robot)
    cons = _path_constraints(constraints, robot)
    for k, (g, p) in enumerate(zip(groups, paths)):
        a, e = float(knots[g[0]]), float(knots[g[-1] + 1])
        st = start if k == 0 else None
        en = end if k == len(groups) - 1 else None
        L = e - a
        # the boundary states and the bounds tabulated in s of the whole are in its
        # coordinate: the part's is (s - a) / L
        part_bounds = checked.restricted(a, e)
        plans.append(plan(robot, p, part_bounds, method, extra=extra, options=options,
                          start=None if st is None else st.scaled(L),
                          end=None if en is None else en.scaled(L),
                          constraints=[c.with_bound(c.bound.restricted(a, e))
                                       for c in cons]))
        spans.append((a, e))
        if plans[-1].status is not Status.OPTIMAL:
            break
    return SegmentedPlan(tuple(plans), tuple(tuple(g) for g in groups[:len(plans)]),
                         tuple(kinds), knots, tuple(spans))
