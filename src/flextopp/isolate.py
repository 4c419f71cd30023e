"""Work in a fresh interpreter: one helper for every caller that must survive a crash or
stop work past a time limit (SCIP's global solve, a batch's time-limited cases).

:class:`Isolated` starts ``python -c`` on :func:`serve` (a fresh interpreter: not fork,
which would copy the parent's threads and locks, e.g. of a BLAS pool or a Dask worker; not
multiprocessing's spawn, which re-imports the caller's main script and fails in a script
without a ``__main__`` guard), in its own process group and killed with its parent thread.
Tasks and results go over a pair of pipes as length-framed pickles; the child's stdout is
discarded (a native library's prints cannot corrupt the frames), its stderr is the
caller's.  A task's exception comes back as the value and is raised in the caller.
"""

from __future__ import annotations

import importlib
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import time
from typing import Any

__all__ = ["Isolated", "serve", "call_isolated", "ChildDied", "send", "recv"]

_FRAME = struct.Struct(">Q")


class ChildDied(ChildProcessError):
    """The child process ended without a result (``how``: its exit code or signal)."""

    def __init__(self, how: str) -> None:
        super().__init__(f"the child process died ({how})")
        self.how = how


def send(fd: int, obj: object) -> None:
    """``obj`` as one length-framed pickle on ``fd``."""
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_FRAME.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes | None:
    """``n`` bytes from ``fd``; None at end of file; TimeoutError past ``deadline``
    (time.monotonic)."""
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


def recv(fd: int, deadline: float | None = None) -> Any:
    """One framed pickle from ``fd``: EOFError at its end, TimeoutError past ``deadline``."""
    head = _read_exact(fd, _FRAME.size, deadline)
    if head is None:
        raise EOFError
    body = _read_exact(fd, _FRAME.unpack(head)[0], deadline)
    if body is None:
        raise EOFError
    return pickle.loads(body)


def _function(target: str) -> Any:
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when the thread that started it ends."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)            # PR_SET_PDEATHSIG
    except (OSError, AttributeError):           # pragma: no cover - other systems
        pass


def serve() -> None:  # pragma: no cover - runs in the child
    """The child's loop; argv: its two pipe ends, the task function ``"module:function"``
    and a set-up function (or ``-``) run before it reports ready.  Tasks in, results (or
    the task's exception) out, until its input closes."""
    rfd, wfd = int(sys.argv[1]), int(sys.argv[2])
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent handles Ctrl-C
    if sys.argv[4] != "-":
        _function(sys.argv[4])()
    run = _function(sys.argv[3])
    send(wfd, "ready")
    while True:
        try:
            task = recv(rfd)
        except EOFError:
            return
        try:
            result = run(task)
        except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent
            result = exc
        send(wfd, result)


class Isolated:
    """A child interpreter that runs ``target(task)`` (``"module:function"``) for each task
    it is given, after ``setup()`` once (``"module:function"``, e.g. a warm-up that loads
    compiled kernels before any task's clock starts).  ``ready_seconds``: how long its
    start may take (imports, the set-up)."""

    def __init__(self, target: str, *, setup: str | None = None,
                 ready_seconds: float = 300.0) -> None:
        c_in, p_out = os.pipe()
        p_in, c_out = os.pipe()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from flextopp.isolate import serve; serve()",
             str(c_in), str(c_out), target, setup or "-"], pass_fds=(c_in, c_out),
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            start_new_session=True)                     # its own process group
        os.close(c_in)
        os.close(c_out)
        self.fd_out, self.fd_in = p_out, p_in
        try:
            if recv(self.fd_in, time.monotonic() + ready_seconds) != "ready":
                raise EOFError
        except (EOFError, TimeoutError):
            self.close()
            raise ChildProcessError("the child process did not start") from None

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def call(self, task: object, timeout: float | None = None) -> Any:
        """``target(task)`` in the child: its value (its exception raised here).  Past
        ``timeout`` s the child is stopped and TimeoutError raised; a child that dies
        raises :class:`ChildDied`."""
        try:
            send(self.fd_out, task)
            result = recv(self.fd_in, None if timeout is None else time.monotonic() + timeout)
        except TimeoutError:
            self.close()
            raise
        except (EOFError, BrokenPipeError, OSError):
            self.close()
            rc = self.proc.returncode
            raise ChildDied(f"signal {-rc}" if rc is not None and rc < 0
                            else f"exit code {rc}") from None
        if isinstance(result, BaseException):
            raise result
        return result

    def close(self) -> None:
        """Stop the child and the processes it started (its group)."""
        for fd in (self.fd_out, self.fd_in):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                self.proc.kill()
        self.proc.wait()


def call_isolated(target: str, task: object, timeout: float | None = None) -> Any:
    """``target(task)`` once in a fresh child (:class:`Isolated`), which is then stopped."""
    child = Isolated(target)
    try:
        return child.call(task, timeout)
    finally:
        child.close()
