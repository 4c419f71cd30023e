"""Stage 6 of the pipeline: the solvers, side by side behind one interface (:mod:`.base`).

Local NLP: :mod:`.banded` (flextopp's banded interior-point method, the default) and
:mod:`.ipopt` (CasADi + IPOPT, the reference and fallback).  Bounds and global optimality:
:mod:`.lifted` (the lifted bilinear program) -> :mod:`.relaxation` (boxes by OBBT, convex
relaxation, lower bound) -> :mod:`.scip` (SCIP branch-and-bound).  Each consumes the canonical constraints of
:mod:`flextopp.core.constraints`; none is imported by the core.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Mapping

import numpy as np

from ..errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from ..core.constraints import CanonicalConstraint
    from ..transcription.quartic import Grid
    from .base import LocalSolver

__all__ = ["LOCAL_SOLVERS", "local_solver"]

#: the local NLP solvers by name; each module is imported only when its solver is used
LOCAL_SOLVERS: tuple[str, ...] = ("banded", "ipopt")


def local_solver(name: str, grid: Grid, eval_u: np.ndarray,
                 constraints: list[CanonicalConstraint],
                 options: Mapping[str, object] | None = None) -> LocalSolver:
    """The local solver ``name`` for this problem structure."""
    if name == "ipopt":
        from .ipopt import solver_for
        return solver_for(grid, eval_u, constraints, dict(options or {}))
    if name == "banded":
        from .banded import banded_solver_for
        return banded_solver_for(grid, eval_u, dict(options or {}))
    raise InvalidInputError("solver", f"unknown local solver; use one of {LOCAL_SOLVERS}",
                            value=name)
