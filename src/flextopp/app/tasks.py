"""What a batch's workers run: one case as a row (:func:`run_case`, which never raises),
under a per-case time limit in a child process (:func:`execute`), and the engine's no-op
(:func:`echo`).  A task carries the case's description, not the robot: the worker builds it,
keeping the last :data:`ROBOT_CACHE_SIZE` robots per process."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np

from ..cache import BoundedCache
from ..errors import InvalidInputError, SolverError
from .child import run_limited
from .casefile import CaseFile, build_case, parse_data

if TYPE_CHECKING:  # pragma: no cover
    import pandas
    from ..model.robot import Robot
    from ..cases import BuiltinCase
    from ..result import Plan

__all__ = ["CaseTask", "run_case", "execute", "echo", "failure_row", "RUN_CASE",
           "ROBOT_CACHE_SIZE", "MESSAGE_CHARS"]

#: robots kept per process (least recently used dropped first); a sweep over K or B builds
#: one robot per value
ROBOT_CACHE_SIZE = 16
#: an error message in a row is cut to this many characters
MESSAGE_CHARS = 2000


# =============================================================================== tasks
@dataclass(frozen=True)
class CaseTask:
    """What a worker receives for one case: its case-file table (built on the worker) or a
    built :class:`CaseFile`, and the batch's per-case settings."""

    id: str
    data: dict[str, Any] | None = None
    base_dir: str = "."
    case: CaseFile | None = field(default=None, repr=False)
    time_limit: float | None = None          #: s of wall time, None: no limit
    trajectories: str | None = None          #: folder of the NPZ trajectories, or None


#: robots built in this process (policy: :data:`ROBOT_CACHE_SIZE`, least recently used out)
ROBOTS: BoundedCache[str, tuple[Robot, BuiltinCase | None]] = BoundedCache(ROBOT_CACHE_SIZE)


def _message(exc: BaseException) -> str:
    text = str(exc) or repr(exc)
    return text if len(text) <= MESSAGE_CHARS else text[:MESSAGE_CHARS - 4] + " ..."


def failure_row(status: str, exc: BaseException) -> dict[str, Any]:
    return {"status": status, "error_type": type(exc).__name__, "error_message": _message(exc)}


def _plan_fields(p: "Plan") -> dict[str, Any]:
    row: dict[str, Any] = {"status": p.status.value, "T": float(p.duration),
                           "solve_seconds": float(p.solve_seconds),
                           "iterations": int(p.iterations),
                           "solver": str(getattr(p, "solver", "ipopt"))}
    if p.verification is not None:
        for k, v in p.verification.peaks.items():
            row[f"peak_{k}"] = float(np.max(v))
    if p.status.value != "optimal":
        row["error_message"] = (str(p.infeasibility) if p.infeasibility is not None
                                else p.message)
    return row


def _write_trajectory(p: "Plan", folder: str, case_id: str, rate: float) -> str:
    name = f"{case_id}.npz"
    tmp = FsPath(folder) / f".{case_id}.{os.getpid()}.tmp.npz"
    p.sample(rate).to_npz(tmp)
    os.replace(tmp, FsPath(folder) / name)
    return name


def run_case(task: CaseTask) -> dict[str, Any]:
    """Plan one case here: the worker's columns of its row (never raises an ``Exception``:
    an invalid case, a failed solve or any error is a row)."""
    from ..planner import plan

    t0 = time.perf_counter()
    row: dict[str, Any]
    try:
        case = task.case
        if case is None:
            assert task.data is not None
            case = build_case(parse_data(task.data), base_dir=task.base_dir, robots=ROBOTS)
        p = plan(case.robot, case.path, case.bounds, case.method, extra=case.extra,
                 options=case.options, start=case.start, end=case.end,
                 constraints=case.constraints)
        row = _plan_fields(p)
        if task.trajectories is not None and p.b is not None:
            try:
                row["trajectory"] = _write_trajectory(p, task.trajectories, task.id,
                                                      case.output.rate)
            except OSError as exc:
                row.update(error_type=type(exc).__name__,
                           error_message=f"trajectory not written: {_message(exc)}")
    except InvalidInputError as exc:
        row = failure_row("invalid_input", exc)
    except SolverError as exc:
        row = failure_row("solver_failure", exc)
    except Exception as exc:  # a batch survives its cases: any error is the case's row
        row = failure_row("error", exc)
    row["wall_seconds"] = time.perf_counter() - t0
    return row


def _worker_address() -> str:
    try:
        from distributed import get_worker
        return str(get_worker().address)
    except (ImportError, ValueError):
        return "in-process"


#: what a planning child runs per case (:func:`flextopp.app.child.run_limited`)
RUN_CASE = "flextopp.app.tasks:run_case"


def execute(task: CaseTask) -> dict[str, Any]:
    """The task of a batch: :func:`run_case`, in a child process under the time limit if
    there is one, and the worker's address."""
    row = run_case(task) if task.time_limit is None else run_limited(RUN_CASE, task,
                                                                      task.time_limit)
    row["worker"] = _worker_address()
    return row


def echo(task: CaseTask) -> dict[str, Any]:
    """A task that returns at once (the benchmark of the engine's overhead)."""
    return {"status": "optimal", "T": 0.0, "worker": _worker_address(), "wall_seconds": 0.0}


