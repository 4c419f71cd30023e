"""Time-limited cases in a child process: a planning child per thread
(:class:`flextopp.isolate.Isolated`), stopped (with its process group) when a case runs past
its limit.  :mod:`flextopp.app.batch` runs its time-limited cases here.

A child warms up before it reports ready: three small plans load (on a fresh install:
compile) the banded solver's numba kernels, so that their compilation is not counted
against the first task's limit.
"""

from __future__ import annotations

import atexit
import os
import threading
import time
from typing import Any

from ..isolate import ChildDied, Isolated

__all__ = ["warm_up", "run_limited", "close_children"]


#: a child's start: imports and the warm-up plan, which on a fresh install compiles the
#: solver's numba kernels (~6 s on a quiet 2-core machine, several times that under load)
_READY_SECONDS = 300.0


def warm_up() -> None:
    """Three small plans before the clock of the first case starts: they import the planner
    and load the banded solver's compiled kernels (compile them, on a fresh install, which
    alone can take longer than a case's time limit), those of nonlinear springs too."""
    from ..cases import load_case
    from ..options import PlanOptions
    from ..planner import plan
    from ..model.springs import PolynomialSpring
    case = load_case("qb-2dof")
    opts = PlanOptions(grid=8, accuracy=False)
    plan(case.robot, case.path, case.bounds, "ed", options=opts)
    # and the kernels of nonlinear springs' rows (a degree-1 polynomial takes their path)
    springs = tuple(PolynomialSpring((float(k),)) for k in case.robot.stiffness)
    plan(case.robot.with_springs(springs), case.path, case.bounds, "ed", options=opts)
    # and the compiled iteration with the rows of closed-form laws (sinh pairs)
    vsa = load_case("qbmove-2dof")
    plan(vsa.robot, vsa.path, vsa.bounds, "ed", options=opts)


def _run(child: Isolated, task: object, limit: float) -> dict[str, Any]:
    """A case's row from ``child``: its own, or one that says it ran past ``limit`` s or
    that the child died."""
    t0 = time.perf_counter()
    try:
        row: dict[str, Any] = child.call(task, limit)
        return row
    except TimeoutError:
        return {"status": "time_limit", "error_type": "TimeoutError",
                "error_message": f"no result within the per-case time limit of "
                f"{limit:g} s (its planning process was stopped)",
                "wall_seconds": time.perf_counter() - t0}
    except ChildDied as exc:
        return {"status": "error", "error_type": "ChildProcessError",
                "error_message": f"the planning process died ({exc.how})",
                "wall_seconds": time.perf_counter() - t0}


#: planning children of this process, one per thread that ran a time-limited case; a child
#: is dropped after a time-out or a crash (the next case starts a new one), all are stopped
#: at exit
_CHILDREN: dict[tuple[int, int, str], Isolated] = {}
_CHILDREN_LOCK = threading.Lock()


def close_children() -> None:
    """Stop every child this process started (at exit, or after an interrupted batch)."""
    with _CHILDREN_LOCK:
        mine = [k for k in _CHILDREN if k[0] == os.getpid()]
        children = [_CHILDREN.pop(k) for k in mine]
    for c in children:
        c.close()


atexit.register(close_children)


def run_limited(target: str, task: object, limit: float) -> dict[str, Any]:
    """``target(task)`` (``"module:function"``) in this thread's child, its row; a row
    with status ``time_limit`` past ``limit`` s (the child is then stopped), ``error``
    when the child dies or cannot start."""
    key = (os.getpid(), threading.get_ident(), target)
    with _CHILDREN_LOCK:
        child = _CHILDREN.get(key)
    if child is None or not child.alive:
        try:
            child = Isolated(target, setup="flextopp.app.child:warm_up",
                             ready_seconds=_READY_SECONDS)
        except ChildProcessError:
            return {"status": "error", "error_type": "ChildProcessError",
                    "error_message": "the planning process did not start"}
        with _CHILDREN_LOCK:
            _CHILDREN[key] = child
    row = _run(child, task, limit)
    if not child.alive:
        with _CHILDREN_LOCK:
            _CHILDREN.pop(key, None)
    return row
