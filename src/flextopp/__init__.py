"""flextopp: time-optimal motion of flexible-joint (series-elastic) robots along a path.

The pipeline, one layer per folder, each importing only the layers before it:

* :mod:`flextopp.model` (robot) -> :mod:`flextopp.path` (paths, re-timing) ->
  :mod:`flextopp.core` (path-projected dynamics, monomials, quantities, constraints) ->
  :mod:`flextopp.transcription` (b(u) on a grid, the problem data) ->
  :mod:`flextopp.solvers` (the banded interior-point solver, the default; IPOPT; lifted
  program, relaxation, SCIP) ->
  :mod:`flextopp.result`, :mod:`flextopp.trajectory`, :mod:`flextopp.verify` ->
  :mod:`flextopp.diagnosis` (infeasibilities), :mod:`flextopp.certify` (lower bounds) ->
  :mod:`flextopp.planner` (``plan``) -> :mod:`flextopp.segments` (plans over joined
  paths), :mod:`flextopp.simulation` (execution on the simulated robot) ->
  :mod:`flextopp.io` (exports, plots) -> :mod:`flextopp.app` (command line, case files,
  reproduction, batches).

The names below are loaded on first use, so that ``import flextopp`` loads neither
Pinocchio nor a solver.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .errors import (FlexToppError, IKError, InvalidInputError, MissingExtraError, PathError,
                     RobotModelError, SolverError)

__version__ = "0.1.0"

#: public name -> module that defines it (imported lazily, PEP 562)
_LAZY = {
    "BUILTIN_NAMES": "cases", "load_case": "cases", "load_robot": "cases",
    "BuiltinCase": "cases",
    "Bound": "core.constraints", "Bounds": "core.constraints", "Method": "core.constraints",
    "Quantity": "core.quantities", "Constraint": "core.path_constraints",
    "Path": "path", "SplinePath": "path", "StraightPath": "path", "CartesianPath": "path",
    "EndClusteredPath": "path", "PathState": "path.states", "SubPath": "path.states",
    "RobotState": "path.states", "JoinedPath": "path.segments",
    "plan_segments": "segments", "SegmentedPlan": "segments",
    "retime": "parametrize", "retime_plan": "parametrize",
    "Robot": "model.robot",
    "Spring": "model.springs", "LinearSpring": "model.springs",
    "PolynomialSpring": "model.springs", "SinhSpring": "model.springs",
    "TabulatedSpring": "model.springs", "AntagonisticPair": "model.pairs",
    "PresetSchedule": "model.pairs", "replan": "replanning",
    "PlanOptions": "options", "plan": "planner",
    "Plan": "result", "Status": "result", "Certificate": "result",
    "SampledTrajectory": "result", "Verification": "result", "Infeasibility": "result",
    "simulate": "simulation", "SimulationOptions": "simulation",
    "load_case_file": "app.casefile",
    "plan_many": "app.batch", "read_results": "app.store",
    "Sweep": "app.sweep", "expand_sweep": "app.sweep",
}

__all__ = sorted(list(_LAZY) + ["FlexToppError", "IKError", "InvalidInputError",
                                "MissingExtraError", "PathError", "RobotModelError",
                                "SolverError", "__version__"])


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'flextopp' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from .app.batch import plan_many
    from .app.store import read_results
    from .app.casefile import load_case_file
    from .app.sweep import Sweep, expand_sweep
    from .cases import BUILTIN_NAMES, BuiltinCase, load_case, load_robot
    from .core.constraints import Bound, Bounds, Method
    from .core.quantities import Quantity
    from .model.robot import Robot
    from .model.pairs import AntagonisticPair, PresetSchedule
    from .model.springs import (LinearSpring, PolynomialSpring, SinhSpring, Spring,
                                TabulatedSpring)
    from .options import PlanOptions
    from .path import CartesianPath, EndClusteredPath, Path, SplinePath, StraightPath
    from .path.segments import JoinedPath
    from .path.states import PathState, RobotState, SubPath
    from .parametrize import retime, retime_plan
    from .planner import plan
    from .replanning import replan
    from .segments import SegmentedPlan, plan_segments
    from .simulation import SimulationOptions, simulate
    from .result import Certificate, Infeasibility, Plan, SampledTrajectory, Status, Verification
