"""Options of :func:`flextopp.plan` as one typed, frozen record (documented defaults)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Mapping

import numpy as np

from .errors import InvalidInputError

__all__ = ["PlanOptions", "MAX_GRID", "SOLVERS", "DENSE_TOLERANCE_RANGE"]

#: accepted values of PlanOptions.dense_tolerance: below 1e-5 the dense check's own
#: accuracy (its 3-point stencil, ~1e-6 of a bound) is no longer small against it
DENSE_TOLERANCE_RANGE = (1e-5, 0.05)

#: accepted values of PlanOptions.solver ("local" is the old name of "ipopt")
SOLVERS = ("banded", "ipopt", "local", "global")

#: the largest grid accepted (T converges at second order: N = 1500 is already ~1e-6)
MAX_GRID = 20_000
#: memory of a local solve per grid interval and joint, bytes (order of magnitude of the
#: constraint Jacobian and its factorisation, ~100 rows per interval and joint)
BYTES_PER_INTERVAL = 200_000


@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`plan` (defaults are the documented ones)."""

    grid: int | Literal["auto"] = 150  #: N, number of grid intervals, or "auto" (see tolerance)
    end_intervals: int = 5          #: intervals at each end sampled finely
    end_points: int = 8             #: sub-intervals of each of those
    refinements: int = 8            #: verification-driven re-solves at most
    midpoints: bool = True          #: also constrain the interval midpoints
    #: IPOPT's options (``plan.ipopt``): used by solver "ipopt" and "global", and by the
    #: banded solver's IPOPT fallback; checked before any solve
    ipopt: Mapping[str, object] = field(default_factory=dict)
    #: "banded" (flextopp's banded interior-point solver, IPOPT as automatic fallback),
    #: "ipopt" (IPOPT alone; "local" is an alias) or "global" (IPOPT, then SCIP)
    solver: str = "banded"
    bound: bool = False             #: also certify a lower bound on T (convex relaxation)
    time_limit: float = 60.0        #: s, the whole plan's time limit (every solver's)
    gap: float = 1e-3               #: relative gap at which SCIP stops
    progress: bool = False          #: live progress line of SCIP on stderr
    check_joint_limits: bool = True  #: reject a path that leaves the URDF position limits
    accuracy: bool = True           #: estimate the error of T by a second solve on N / 2
    tolerance: float = 1e-3         #: relative error of T at which grid="auto" stops
    #: dense contract: an optimal plan's dense peaks are within 1 + dense_tolerance of
    #: every bound of its method (the refinement adds constraint points until they are)
    dense_tolerance: float = 1e-3
    #: an antagonistic pair's stiffness preset: "fixed" (the robot's, constant or a schedule
    #: in s) or "planned" (p(s) chosen with the motion to minimise T, docs/formulation.md
    #: §7.3; every joint a sinh pair)
    preset: Literal["fixed", "planned"] = "fixed"
    #: rad, (lowest, highest) preset of a planned one; None: (0, the deflection bound)
    preset_bounds: tuple[float, float] | None = None
    #: rad/s, the bound on |dp/dt| of a planned preset; None: none (the motors' velocity
    #: bounds limit it)
    preset_rate: float | None = None

    def _check_preset(self) -> None:
        if self.preset not in ("fixed", "planned"):
            raise InvalidInputError("preset", "use 'fixed' or 'planned'", value=self.preset)
        if self.preset_bounds is not None:
            try:
                lo, hi = (float(v) for v in self.preset_bounds)
            except (TypeError, ValueError):
                raise InvalidInputError("preset_bounds", "expected (lowest, highest) in rad",
                                        value=self.preset_bounds) from None
            if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
                raise InvalidInputError("preset_bounds", "expected 0 <= lowest < highest "
                                        "(rad)", value=self.preset_bounds)
        if self.preset_rate is not None and not (
                isinstance(self.preset_rate, (int, float)) and self.preset_rate > 0
                and np.isfinite(self.preset_rate)):
            raise InvalidInputError("preset_rate", "must be a positive number (rad/s)",
                                    value=self.preset_rate)

    @property
    def intervals(self) -> int:
        """N as a number (``grid="auto"`` is resolved by :func:`flextopp.plan`)."""
        if isinstance(self.grid, str):
            raise InvalidInputError("grid", "a fixed number of intervals is needed here "
                                    "(grid=\"auto\" is resolved by plan())", value=self.grid)
        return int(self.grid)

    def validated(self) -> "PlanOptions":
        if not (isinstance(self.tolerance, (int, float)) and 0 < self.tolerance < 1):
            raise InvalidInputError("tolerance", "relative tolerance must be in (0, 1)",
                                    value=self.tolerance)
        lo, hi = DENSE_TOLERANCE_RANGE
        if not (isinstance(self.dense_tolerance, (int, float))
                and not isinstance(self.dense_tolerance, bool)
                and lo <= self.dense_tolerance <= hi):
            raise InvalidInputError("dense_tolerance", f"must be a number in [{lo:g}, {hi:g}] "
                                    "(a fraction of each bound)", value=self.dense_tolerance)
        self._check_preset()
        if self.grid == "auto":
            return self
        if isinstance(self.grid, bool) or not isinstance(self.grid, (int, np.integer)) \
                or self.grid < 8:
            raise InvalidInputError("grid", "number of grid intervals must be an integer "
                                    ">= 8 or \"auto\"", value=self.grid)
        if self.grid > MAX_GRID:
            raise InvalidInputError("grid", f"at most {MAX_GRID} intervals: the local solve "
                                    f"holds ~{BYTES_PER_INTERVAL // 1000} kB per interval "
                                    f"and joint, so N = {self.grid} would need about "
                                    f"{self.grid * BYTES_PER_INTERVAL / 1e9:,.0f} GB per joint",
                                    value=self.grid)
        if self.end_intervals < 0:
            raise InvalidInputError("end_intervals", "must be >= 0", value=self.end_intervals)
        if self.end_points < 1:
            raise InvalidInputError("end_points", "must be >= 1", value=self.end_points)
        if not isinstance(self.refinements, (int, np.integer)) or self.refinements < 0:
            raise InvalidInputError("refinements", "must be an integer >= 0",
                                    value=self.refinements)
        if self.solver not in SOLVERS:
            raise InvalidInputError("solver", "use 'banded', 'ipopt' (alias 'local') or "
                                    "'global'", value=self.solver)
        if not (isinstance(self.time_limit, (int, float)) and self.time_limit > 0):
            raise InvalidInputError("time_limit", "must be a positive number of seconds",
                                    value=self.time_limit)
        if not (isinstance(self.gap, (int, float)) and 0 <= self.gap < 1):
            raise InvalidInputError("gap", "relative gap must be in [0, 1)", value=self.gap)
        return self
