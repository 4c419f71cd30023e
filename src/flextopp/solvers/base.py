"""What every solver of the local NLP returns: an outcome, mapped onto the plan's status by
the planner, and the piecewise-quartic state vector z of :mod:`flextopp.transcription`."""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ..core.constraints import CanonicalConstraint

__all__ = ["SolveOutcome", "Effort", "LocalSolution", "LocalSolver", "B_MIN"]

#: floor on b = (du/dt)^2 at evaluation and quadrature points (keeps 1/sqrt(b) finite); far
#: below any b of a real motion (u' >= 1e-4 / s would mean a 10^4 s motion).
B_MIN = 1e-8


class SolveOutcome(str, Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    TIME_LIMIT = "time_limit"
    FAILURE = "solver_failure"


@dataclass(frozen=True)
class Effort:
    """What solving took: solver seconds and iterations; the planner's stages add theirs
    (``a + b``) into the plan's ``solve_seconds`` and ``iterations``."""

    seconds: float = 0.0
    iterations: int = 0

    def __add__(self, other: Effort) -> Effort:
        return Effort(self.seconds + other.seconds, self.iterations + other.iterations)


@dataclass(frozen=True)
class LocalSolution:
    """A local solve's result: outcome, state vector z (piecewise-quartic layout of
    :func:`flextopp.transcription.quartic.state_maps`), objective, effort, solver message
    and the name of the solver that produced it ("banded", "ipopt"; "" when unknown).
    ``warm``: the solver's own final iterate (primal, slacks, multipliers, barrier
    parameter) for a warm start of a re-solve with added rows, or None; opaque to callers
    (the banded solver's :class:`flextopp.solvers.banded.WarmStart`)."""

    outcome: SolveOutcome
    z: np.ndarray
    objective: float
    iterations: int
    seconds: float
    message: str
    solver: str = ""
    warm: object | None = None

    @property
    def effort(self) -> Effort:
        return Effort(self.seconds, self.iterations)

    def with_effort(self, effort: Effort) -> LocalSolution:
        """This solution with ``effort`` as its seconds and iterations."""
        return replace(self, seconds=effort.seconds, iterations=effort.iterations)


class LocalSolver(Protocol):
    """One local NLP solver for one problem structure (grid, evaluation points, constraint
    kinds); :meth:`solve` takes the numbers of the canonical constraints and a start z0,
    and ``warm``: the ``LocalSolution.warm`` of an earlier solve of this solver kind (a
    solver that cannot use it ignores it)."""

    name: str

    def solve(self, constraints: list[CanonicalConstraint], z0: np.ndarray,
              warm: object | None = None) -> LocalSolution:  # pragma: no cover - protocol
        ...
