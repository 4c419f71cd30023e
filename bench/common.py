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
