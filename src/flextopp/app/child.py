"""Time-limited work in a child process: a planning child per thread, fed over a pair of
pipes with length-framed pickles, stopped (with its process group) when a task runs past
its limit.  :mod:`flextopp.app.batch` runs its time-limited cases here.

A child warms up before it reports ready: two small plans load (on a fresh install:
compile) the banded solver's numba kernels, so that their compilation is not counted
against the first task's limit.
"""

from __future__ import annotations

import atexit
import importlib
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Any

__all__ = ["Child", "child_main", "run_limited", "close_children"]


_FRAME = struct.Struct(">Q")
#: a child's start: imports and the warm-up plan, which on a fresh install compiles the
#: solver's numba kernels (~6 s on a quiet 2-core machine, several times that under load)
_READY_SECONDS = 300.0


def _send(fd: int, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_FRAME.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes | None:
    """``n`` bytes from ``fd``; None at end of file; TimeoutError past ``deadline``."""
    buf = bytearray()
    while len(buf) < n:
        wait = None if deadline is None else deadline - time.monotonic()
        if wait is not None and wait <= 0:
            raise TimeoutError
        ready, _, _ = select.select([fd], [], [], wait)
        if not ready:
            raise TimeoutError
        chunk = os.read(fd, min(n - len(buf), 1 << 20))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


def _recv(fd: int, deadline: float | None = None) -> Any:
    head = _read_exact(fd, _FRAME.size, deadline)
    if head is None:
        raise EOFError
    body = _read_exact(fd, _FRAME.unpack(head)[0], deadline)
    if body is None:
        raise EOFError
    return pickle.loads(body)


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when the thread that started it ends."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)            # PR_SET_PDEATHSIG
    except (OSError, AttributeError):           # pragma: no cover - other systems
        pass


def _warm_up() -> None:
    """Two small plans before the clock of the first case starts: they import the planner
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


def child_main() -> None:
    """The loop of a child: tasks in, rows out, until its input closes; argv: its two pipe
    ends and the task function ``"module:function"``."""
    rfd, wfd = int(sys.argv[1]), int(sys.argv[2])
    module, name = sys.argv[3].split(":")
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent handles Ctrl-C
    _warm_up()
    run = getattr(importlib.import_module(module), name)
    _send(wfd, "ready")
    while True:
        try:
            task = _recv(rfd)
        except EOFError:
            return
        _send(wfd, run(task))


class Child:
    """A child process that plans cases, so that one past its time limit can be stopped
    (with the processes it started: it leads its own process group)."""

    def __init__(self, target: str) -> None:
        c_in, p_out = os.pipe()
        p_in, c_out = os.pipe()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from flextopp.app.child import child_main; child_main()",
             str(c_in), str(c_out), target], pass_fds=(c_in, c_out), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, start_new_session=True)   # its own process group
        os.close(c_in)
        os.close(c_out)
        self.fd_out, self.fd_in = p_out, p_in
        try:
            if _recv(self.fd_in, time.monotonic() + _READY_SECONDS) != "ready":
                raise EOFError
        except (EOFError, TimeoutError):
            self.close()
            raise ChildProcessError("the planning process did not start") from None

    def run(self, task: object, limit: float) -> dict[str, Any]:
        t0 = time.perf_counter()
        try:
            _send(self.fd_out, task)
            row: dict[str, Any] = _recv(self.fd_in, time.monotonic() + limit)
            return row
        except TimeoutError:
            self.close()
            return {"status": "time_limit", "error_type": "TimeoutError",
                    "error_message": f"no result within the per-case time limit of "
                    f"{limit:g} s (its planning process was stopped)",
                    "wall_seconds": time.perf_counter() - t0}
        except (EOFError, BrokenPipeError, OSError):
            self.close()
            rc = self.proc.returncode
            how = f"signal {-rc}" if rc is not None and rc < 0 else f"exit code {rc}"
            return {"status": "error", "error_type": "ChildProcessError",
                    "error_message": f"the planning process died ({how})",
                    "wall_seconds": time.perf_counter() - t0}

    def close(self) -> None:
        for fd in (self.fd_out, self.fd_in):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.proc.poll() is None:
            try:        # the group: also a child of the case's own (SCIP runs in one)
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                self.proc.kill()
        self.proc.wait()


#: planning children of this process, one per thread that ran a time-limited case; a child
#: is dropped after a time-out or a crash (the next case starts a new one), all are stopped
#: at exit
_CHILDREN: dict[tuple[int, int, str], Child] = {}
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
    if child is None or child.proc.poll() is not None:
        try:
            child = Child(target)
        except ChildProcessError as exc:
            return {"status": "error", "error_type": type(exc).__name__,
                    "error_message": str(exc)}
        with _CHILDREN_LOCK:
            _CHILDREN[key] = child
    row = child.run(task, limit)
    if child.proc.poll() is not None:
        with _CHILDREN_LOCK:
            _CHILDREN.pop(key, None)
    return row
