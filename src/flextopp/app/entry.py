"""The process of the ``flextopp`` command (and of ``python -m flextopp``): :func:`run`.

A command that runs one job (``plan``, ``retime``, ``simulate``, ``reproduce``, ``robots``,
``examples``) runs without Python's cycle collector and ends its process as soon as its
outputs are flushed, without the interpreter's teardown.  Measured on the built-in ``plan``
commands (docs/bench/planners.md): the collector's passes over the objects of the imports
and of numba's kernel loading, and the teardown of those objects at exit, were a third of
the whole command's wall time; the peak memory of a plan, of ``--grid auto`` on panda-sea
and of a planned preset (IPOPT) is the same without the collector, whose cycles such a
job leaves are freed with the process.  ``batch`` (many plans in one process, a Dask
cluster, planning children) keeps both.
"""

from __future__ import annotations

import atexit
import gc
import os
import sys
from typing import NoReturn

__all__ = ["run", "ONE_JOB"]

#: the commands that run one job in their process
ONE_JOB = frozenset({"plan", "retime", "simulate", "reproduce", "robots", "examples"})


def _command(argv: list[str]) -> str | None:
    """The command of a command line: its first word that is not an option (``--debug``,
    the only option before the command, takes no value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def run() -> NoReturn:
    """``flextopp`` with this process's command line; its exit code ends the process."""
    one_job = _command(sys.argv[1:]) in ONE_JOB
    if one_job:
        gc.disable()
    try:
        from .cli import main       # (the planner's imports, after the collector is off)
        code = main()
    except SystemExit as exc:       # argparse: --help, a usage error
        if not (one_job and (exc.code is None or isinstance(exc.code, int))):
            raise
        code = exc.code or 0
    if not one_job:
        raise SystemExit(code)
    _end(code)


def _end(code: int) -> NoReturn:
    """End the process with ``code`` now: the exit handlers run (logging's flush among
    them), the standard streams are flushed, the interpreter's teardown is skipped."""
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass        # (a reader that went away, or a stream already closed)
    os._exit(code)
