"""Helpers shared by the benchmarks: wall-clock medians and a markdown writer."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from dataclasses import dataclass
from typing import Callable

import numpy as np

import flextopp as ft
import flextopp.planner as P
from flextopp.constraints import METHOD_QUANTITIES, CanonicalConstraint, constraints_for
from flextopp.transcription import Grid

DOCS = Path(__file__).resolve().parent.parent / "docs"


def median_seconds(fn: Callable[[], object], repeat: int = 7, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def write_section(name: str, lines: list[str]) -> None:
    """Write bench output to docs/bench/<name>.md (overwritten every run)."""
    out = DOCS / "bench"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


@dataclass
class FirstNLP:
    """The first NLP that ``plan()`` solves for a built-in case (grid, sampling, canonical
    constraints, the constant-speed guess kappa)."""

    grid: Grid
    u: np.ndarray
    canon: list[CanonicalConstraint]
    kappa: float

    def guess(self, scale: float = 0.9) -> np.ndarray:
        z = np.zeros(self.grid.n_z)
        z[: self.grid.N + 1] = scale * self.kappa
        return z


def first_nlp(name: str, method: str, N: int) -> FirstNLP:
    c = ft.load_case(name)
    opts = ft.PlanOptions(grid=N)
    cons = constraints_for(METHOD_QUANTITIES[ft.Method.parse(method)], c.bounds)
    order = max(P.TIME_DERIVATIVE_ORDER[x.quantity] for x in cons)
    path = ft.EndClusteredPath(c.path, order)
    grid = P.Grid.uniform(N)
    u = P._eval_points(grid, opts)
    canon = P._canonical(c.robot, path, cons, u)
    return FirstNLP(grid, u, canon, P._constant_guess(canon, u))
