"""Planning the stiffness preset with the motion (``PlanOptions(preset="planned")``,
docs/formulation.md §7.3).

1. Plan at constant presets: the robot's own (a schedule's mean) and START_PRESETS common
   ones spread over the preset's range (T alone on the NLP's points: no refinement, no
   accuracy estimate).  The starts are the robot's own and the fastest common one:
   feasible points of the planned problem, and what the result is never slower than (T
   over a constant preset has several local minima, docs/bench/vsa.md, and so has the
   planned problem: on qbmove-2dof at N = 60 with presets in (0.05, 0.8) rad IPOPT ends at
   T = 0.5717 s from the default presets, 0.6332 s from the fastest common one, 0.717 rad;
   at N = 150 with the default bounds both reach 0.5700 s).
2. From each start's plan, on its grid, IPOPT minimises T over b(u) and each joint's
   preset p(u) together (:func:`flextopp.solvers.preset.solve_preset`); the fastest wins.
3. The presets found become a schedule p(s) (:class:`flextopp.PresetSchedule`, through the
   grid's nodes) and the robot with it is planned as any other (the banded solver, the
   refinement, the dense verification, the accuracy estimate): the plan returned, unless it
   is not faster than step 1's, which is returned then.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Iterable, cast

import numpy as np

from .core.constraints import Bound, Bounds, Method
from .core.dynamics import ProjectedDynamics
from .core.path_constraints import Constraint as PathConstraint
from .core.quantities import Quantity
from .errors import InvalidInputError
from .model.pairs import AntagonisticPair, PresetSchedule
from .model.robot import Robot
from .model.springs import Spring
from .options import PlanOptions
from .path.base import Path
from .path.states import PathState, RobotState
from .planner import plan
from .result import Plan, Status
from .solvers.base import SolveOutcome
from .solvers.preset import PresetNLP, PresetSolution, check_planned_robot
from .transcription.problem import Transcription, transcribe
from .transcription.quartic import PiecewiseQuartic

__all__ = ["plan_planned_preset"]

logger = logging.getLogger("flextopp")


def _pairs(robot: Robot) -> list[AntagonisticPair]:
    """The robot's pairs (every joint has one: :func:`check_planned_robot`)."""
    return [cast(AntagonisticPair, s) for s in robot.springs]


def _preset_bounds(robot: Robot, bounds: Bounds, opts: PlanOptions
                   ) -> tuple[np.ndarray, np.ndarray]:
    n = robot.n
    if opts.preset_bounds is not None:
        lo, hi = (float(v) for v in opts.preset_bounds)
        return np.full(n, lo), np.full(n, hi)
    d = bounds.validated(robot).get(Quantity.ELASTIC_DEFLECTION)
    if d is None or d.s_table is not None:
        raise InvalidInputError("preset_bounds", "a planned preset needs its bounds, or a "
                                "constant elastic_deflection bound to take (0, it)")
    return np.zeros(n), np.minimum(np.abs(np.asarray(d.lower, float)),
                                   np.abs(np.asarray(d.upper, float)))


def plan_planned_preset(robot: Robot, path: Path, bounds: Bounds, method: Method | str,
                        *, extra: Iterable = (), options: PlanOptions,
                        start: PathState | RobotState | None = None,
                        end: PathState | None = None,
                        constraints: Iterable[PathConstraint] = ()) -> Plan:
    """:func:`flextopp.plan` with ``options.preset == "planned"`` (the module docstring)."""
    opts = options.validated()
    check_planned_robot(robot)
    for name, st in (("start", start), ("end", end)):
        if st is not None and not (isinstance(st, PathState) and st.is_rest
                                   and st.s in (None, 0.0, 1.0)):
            raise InvalidInputError(name, "a planned preset is planned from rest to rest, "
                                    "on the whole path", value=type(st).__name__)
    lo, hi = _preset_bounds(robot, bounds, opts)
    deadline = time.perf_counter() + opts.time_limit
    fixed = replace(opts, preset="fixed")
    cons = tuple(constraints)
    extra = tuple(extra)

    def within(o: PlanOptions) -> PlanOptions:
        """``o`` with the time left of the whole plan's limit."""
        return replace(o, time_limit=max(1e-3, deadline - time.perf_counter()))

    def fixed_plan(r: Robot, extra_cons: tuple = ()) -> Plan:
        return plan(r, path, bounds, method, extra=extra, options=within(fixed),
                    constraints=cons + extra_cons)

    starts = _starts(robot, path, bounds, method, extra, within(fixed), cons, lo, hi)
    if not starts:          # no constant preset plans: the robot's own plan says why
        return fixed_plan(robot)
    law = [s.spring for s in _pairs(robot)]
    rate = None if opts.preset_rate is None else np.full(robot.n, opts.preset_rate)
    best: PresetSolution | None = None
    p_first, first = min(starts, key=lambda st: st[1].duration)
    grid = first.grid
    nlp, tr = _nlp(robot, law, p_first, grid, path, bounds, method, extra, fixed, cons,
                   lo, hi, rate, deadline - time.perf_counter())
    for p0, pl in starts:
        if pl.b is None or pl.b.grid.N != grid or time.perf_counter() >= deadline:
            continue                        # (grid "auto" may differ between starts)
        sol = nlp.solve(pl.b.z, p0)
        logger.info("planned preset from %s rad: IPOPT %s in %d iterations, %.2f s: T "
                    "%.6g s (constant presets: %.6g s)", np.round(p0, 4), sol.message,
                    sol.iterations, sol.seconds, sol.objective, pl.duration)
        if sol.outcome is SolveOutcome.OPTIMAL and (best is None
                                                     or sol.objective < best.objective):
            best = sol
    tried = "; ".join(", ".join(f"{p:.4g}" for p in p0) for p0, _ in starts)

    def keep_first(why: str) -> Plan:
        """The fastest constant presets' plan (with the options asked for)."""
        p = fixed_plan(robot.with_springs([AntagonisticPair(w, v)
                                           for w, v in zip(law, p_first)]))
        return replace(p, message=f"{p.message}; {why}: the fastest of the constant presets "
                       f"{tried} rad kept")

    if best is None:
        return keep_first("the planned preset was not found")
    # the presets in the path's coordinate at 8 points per interval of their grid
    uu = np.linspace(0.0, 1.0, 8 * best.pgrid.N + 1)
    s_nodes = tr.path.phi(uu)
    springs: list[Spring] = []
    for j, w in enumerate(law):
        pj = np.clip(PiecewiseQuartic(best.pgrid, best.zp[j]).states(uu)[0], lo[j], hi[j])
        springs.append(AntagonisticPair.scheduled(w, s_nodes, pj))
    scheduled = robot.with_springs(springs)
    # a rate bound stays a bound of the plan of the schedule (with p fixed, a bound on b)
    rate_row = () if rate is None else (preset_rate_constraint(scheduled, float(rate[0])),)
    planned = fixed_plan(scheduled, rate_row)
    if planned.status is not Status.OPTIMAL:
        return keep_first(f"the planned preset was {planned.status.value} "
                          f"(T {planned.duration:.6g} s)")
    said = (f"{planned.message}; preset planned with the motion (T {first.duration:.6g} s "
            f"on the grid's points at the fastest of the constant presets {tried} rad")
    if planned.duration < first.duration:
        # (faster than that start on the grid's points, so than its refined plan too: a
        # refinement only adds rows)
        return replace(planned, message=said + ")")
    # the start's T is on the grid's points only: its refined plan decides
    kept = keep_first(f"the planned preset was not faster (T {planned.duration:.6g} s)")
    if kept.status is Status.OPTIMAL and kept.duration <= planned.duration:
        return kept
    return replace(planned, message=said + f", {kept.duration:.6g} s refined)")


@dataclass(frozen=True)
class _PresetRate:
    """The rows of the preset's rate p_dot = p_s(s) s_dot = sqrt(b) p_s(s) s_u per joint
    (a picklable callable: a :class:`flextopp.Constraint`'s rows; ``pd.coord`` is the
    path coordinate's jet, there for a robot with a schedule)."""

    schedules: tuple[PresetSchedule, ...]

    def __call__(self, robot: Robot, pd: ProjectedDynamics) -> tuple[np.ndarray, ...]:
        assert pd.coord is not None
        s, s1 = pd.coord[:, 0], pd.coord[:, 1]
        return (np.stack([sch.jet(s, 1)[1] * s1 for sch in self.schedules], axis=1),)


def preset_rate_constraint(robot: Robot, rate: float) -> PathConstraint:
    """|p_dot| <= ``rate`` (rad/s) for each joint's scheduled preset, as a user constraint
    named ``preset_rate``: planned, verified densely and sampled like any other."""
    sch = tuple(cast(PresetSchedule, getattr(s, "schedule")) for s in robot.springs)
    return PathConstraint(name="preset_rate", order=1, rows=_PresetRate(sch),
                          bound=Bound.symmetric(np.full(robot.n, rate)),
                          labels=tuple(robot.joint_names), kind="preset_rate", unit="rad/s")


def _nlp(robot: Robot, law: list, p0: np.ndarray, grid: int, path: Path, bounds: Bounds,
         method: Method | str, extra: tuple, fixed: PlanOptions, cons: tuple,
         lo: np.ndarray, hi: np.ndarray, rate: np.ndarray | None, seconds: float
         ) -> tuple[PresetNLP, Transcription]:
    """The planned preset's NLP on ``grid`` intervals and the transcription it is of (the
    presets as flat schedules, so that the transcription carries the path coordinate the
    presets are read in; its rows' bounds and link-side rows do not depend on p)."""
    flat = robot.with_springs([AntagonisticPair.scheduled(w, [0.0, 1.0], [p, p])
                               for w, p in zip(law, p0)])
    tr = transcribe(flat, path, bounds, method, extra=extra,
                    options=replace(fixed, grid=grid), constraints=cons, check=False)
    return PresetNLP(flat, tr.grid, tr.u, tr.pd, tr.canon, (lo, hi), rate,
                     knots=max(MIN_KNOTS, grid // 2), time_limit=max(1e-3, seconds)), tr


#: the presets' grid: half of b's intervals, at least MIN_KNOTS.  On qbmove-2dof at N = 150
#: (T of IPOPT's NLP, iterations): 16 intervals 0.59695 s (38), 32 0.59473 (41), 64 0.59389
#: (38), 75 0.59381 (40), 100 0.59357 (72), 150 = N not converged (1190 iterations); at
#: N = 300 with 150 intervals 0.59326 (43), against an independent time-domain optimal
#: control with the presets as states 0.59272 at 400 steps (tests/test_preset.py)
MIN_KNOTS = 16


#: constant presets tried for the start, spread over the preset's range
START_PRESETS = 8


def _starts(robot: Robot, path: Path, bounds: Bounds, method: Method | str, extra: tuple,
            fixed: PlanOptions, cons: tuple, lo: np.ndarray, hi: np.ndarray
            ) -> list[tuple[np.ndarray, Plan]]:
    """The constant presets the planned one starts from and their plans on the NLP's own
    points (no refinement, no accuracy estimate): the robot's own (if it plans) and the
    fastest of START_PRESETS common ones spread over (lo, hi); the result is never slower
    than the fastest of these, refined."""
    pairs = _pairs(robot)
    own = np.array([float(np.mean(s.preset_at(np.linspace(0, 1, 33)))) for s in pairs])
    for j, (name, p) in enumerate(zip(robot.joint_names, own)):
        if not lo[j] <= p <= hi[j]:
            raise InvalidInputError("preset_bounds", f"the robot's preset {p:.6g} rad is "
                                    f"outside ({lo[j]:g}, {hi[j]:g})", joint=name, value=p)
    top, bottom = float(np.min(hi)), float(np.max(lo))
    # each start's plan on the NLP's own points (no refinement: a feasible point of the
    # planned NLP, whose rows are at those points; its dense peak may exceed the contract
    # between them, BOUND_EXCEEDED then), 0.56 of the refined plans' time on qbmove-2dof
    quick = replace(fixed, accuracy=False, refinements=0)
    out: list[tuple[np.ndarray, Plan]] = []
    best: tuple[np.ndarray, Plan] | None = None
    for k, p in enumerate([own] + [np.full(robot.n, v) for v in
                                   np.linspace(bottom, top, START_PRESETS + 2)[1:-1]]):
        r = robot.with_springs([AntagonisticPair(s.spring, float(v))
                                for s, v in zip(pairs, p)])
        pl = plan(r, path, bounds, method, extra=extra, options=quick, constraints=cons)
        logger.debug("planned preset: start %s rad: %s, T %.6g s", np.round(p, 4),
                     pl.status.value, pl.duration)
        if pl.status not in (Status.OPTIMAL, Status.BOUND_EXCEEDED) or pl.b is None:
            continue
        if k == 0:
            out.append((p, pl))
        elif best is None or pl.duration < best[1].duration:
            best = (p, pl)
    return out + ([best] if best is not None else [])
