"""Planning the stiffness preset with the motion (``PlanOptions(preset="planned")``,
docs/formulation.md §7.3).

1. Plan with the robot's own presets (constant, or a schedule): a feasible point of the
   planned problem, and what the result is never slower than.
2. On that plan's grid, IPOPT minimises T over b(u) and each joint's preset p(u) together
   (:func:`flextopp.solvers.preset.solve_preset`), from that plan's motion and presets.
3. The presets found become a schedule p(s) (:class:`flextopp.PresetSchedule`, through the
   grid's nodes) and the robot with it is planned as any other (the banded solver, the
   refinement, the dense verification, the accuracy estimate): the plan returned, unless it
   is not faster than step 1's, which is returned then.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Iterable

import numpy as np

from .core.constraints import Bounds, Method
from .core.path_constraints import Constraint as PathConstraint
from .core.quantities import Quantity
from .errors import InvalidInputError
from .model.pairs import AntagonisticPair
from .model.robot import Robot
from .options import PlanOptions
from .path.base import Path
from .path.states import PathState, RobotState
from .planner import plan
from .result import Plan, Status
from .solvers.base import SolveOutcome
from .solvers.preset import check_planned_robot, solve_preset
from .transcription.problem import transcribe

__all__ = ["plan_planned_preset"]

logger = logging.getLogger("flextopp")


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
        if st is not None and not (isinstance(st, PathState) and st.is_rest):
            raise InvalidInputError(name, "a planned preset is planned from rest to rest",
                                    value=type(st).__name__)
    lo, hi = _preset_bounds(robot, bounds, opts)
    fixed = replace(opts, preset="fixed")
    cons = tuple(constraints)
    extra = tuple(extra)
    first = plan(robot, path, bounds, method, extra=extra, options=fixed,
                 constraints=cons)
    if first.status is not Status.OPTIMAL or first.b is None:
        return first
    # the robot's presets as schedules (constant ones: flat), so that the transcription
    # carries the path coordinate the presets are read in
    p0 = np.array([float(np.mean(s.preset_at(np.linspace(0, 1, 33)))) for s in robot.springs])
    for j, (name, p) in enumerate(zip(robot.joint_names, p0)):
        if not lo[j] <= p <= hi[j]:
            raise InvalidInputError("preset_bounds", f"the robot's preset {p:.6g} rad is "
                                    f"outside ({lo[j]:g}, {hi[j]:g})", joint=name, value=p)
    flat = robot.with_springs([AntagonisticPair.scheduled(s.spring, [0.0, 1.0], [p, p])
                               for s, p in zip(robot.springs, p0)])
    tr = transcribe(flat, path, bounds, method, extra=extra,
                    options=replace(fixed, grid=first.grid), constraints=cons, check=False)
    z0 = first.b.z if first.b.grid.N == tr.grid.N else None
    if z0 is None:
        raise InvalidInputError("grid", "the first plan's grid differs from the "
                                "transcription's", value=first.grid)
    sol = solve_preset(flat, tr.grid, tr.u, tr.pd, tr.canon, z0, p0, (lo, hi),
                       None if opts.preset_rate is None else np.full(robot.n, opts.preset_rate),
                       time_limit=opts.time_limit)
    logger.info("planned preset: IPOPT %s in %d iterations, %.2f s: T %.6g s (fixed presets "
                "%.6g s)", sol.message, sol.iterations, sol.seconds, sol.objective,
                first.duration)
    if sol.outcome is not SolveOutcome.OPTIMAL:
        return replace(first, message=f"{first.message}; the planned preset was not found "
                       f"({sol.message}): the robot's presets kept")
    # the presets in the path's coordinate at 8 points per interval of their grid
    from .transcription.quartic import PiecewiseQuartic
    uu = np.linspace(0.0, 1.0, 8 * sol.pgrid.N + 1)
    s_nodes = tr.path.phi(uu)
    springs = []
    for j, s in enumerate(robot.springs):
        pj = np.clip(PiecewiseQuartic(sol.pgrid, sol.zp[j]).states(uu)[0], lo[j], hi[j])
        springs.append(AntagonisticPair.scheduled(s.spring, s_nodes, pj))
    planned = plan(robot.with_springs(springs), path, bounds, method, extra=extra,
                   options=fixed, constraints=cons)
    if planned.status is not Status.OPTIMAL or planned.duration >= first.duration:
        why = ("not faster" if planned.status is Status.OPTIMAL else planned.status.value)
        return replace(first, message=f"{first.message}; the planned preset was {why} "
                       f"(T {planned.duration:.6g} s): the robot's presets kept")
    return replace(planned, message=f"{planned.message}; preset planned with the motion "
                   f"(T {first.duration:.6g} s with the robot's)")
