"""flextopp: time-optimal motion of flexible-joint (series-elastic) robots along a path.

Pipeline, one module per stage: :mod:`robot` -> :mod:`path` -> :mod:`dynamics` (path-projected
rigid dynamics) -> :mod:`quantities` (every signal in one canonical form) ->
:mod:`constraints` (bounds and methods) -> :mod:`transcription` (b(u) on a grid) ->
:mod:`solver` (CasADi + IPOPT) -> :mod:`result` (plan, verification, export).
Global optimality: :mod:`lifted` (the lifted bilinear program) -> :mod:`relaxation` (boxes by
OBBT, convex relaxation, lower bound) -> :mod:`global_solver` (SCIP branch-and-bound).
"""

from .builtins import BUILTIN_NAMES, load_case, load_robot
from .constraints import Bound, Bounds, Method
from .errors import (FlexToppError, IKError, InvalidInputError, PathError, RobotModelError,
                     SolverError)
from .path import CartesianPath, EndClusteredPath, Path, SplinePath, StraightPath
from .planner import PlanOptions, plan
from .quantities import Quantity
from .result import Certificate, Plan, Status
from .robot import Robot

__version__ = "0.1.0"

__all__ = ["BUILTIN_NAMES", "load_case", "load_robot", "Bound", "Bounds", "Method",
           "FlexToppError", "IKError", "InvalidInputError", "PathError", "RobotModelError",
           "SolverError", "CartesianPath", "EndClusteredPath", "Path", "SplinePath",
           "StraightPath", "PlanOptions", "plan", "Quantity", "Plan", "Status", "Robot",
           "Certificate"]
