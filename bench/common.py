"""Helpers shared by the benchmarks: wall-clock medians and a markdown writer."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Callable

import flextopp as ft
from flextopp.transcription import Transcription, transcribe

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


def first_nlp(name: str, method: str, N: int) -> Transcription:
    """The first NLP that ``plan()`` solves for a built-in case."""
    c = ft.load_case(name)
    return transcribe(c.robot, c.path, c.bounds, method, options=ft.PlanOptions(grid=N))


def executed_error_panel(ax, runs, title: str, fontsize: float | None = None) -> None:
    """The panel of the spring benchmarks' figures: for each (executed result, the plan it
    executed, label, line style) the largest link error |q - q_planned| over time."""
    import numpy as np
    for r, p, lab, st in runs:
        ref = p.sample(1000.0)
        m = min(len(ref.t), len(r.t))
        err = np.abs(r.signals["q"][:m] - ref.q[:m]).max(axis=1)
        ax.semilogy(r.t[:m], np.maximum(err, 1e-9), st, label=lab)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max |q - q_planned| [rad]")
    ax.set_title(title)
    ax.legend(fontsize=fontsize)
