"""Progress of long work (a batch, ``grid="auto"``, global mode), the standard way.

* Every stage logs to ``logging.getLogger("flextopp")`` (INFO: one record per grid of
  ``grid="auto"``, the start and end of a batch and, at most every PLAIN_EVERY seconds, how
  far it is; DEBUG: every case).  A library user sees them by configuring logging; the
  command line prints INFO records on stderr.
* ``progress=`` of the long calls takes ``False`` (nothing), ``True`` (a line on stderr:
  rewritten in place when stderr is a terminal, else a plain line at most every
  PLAIN_EVERY seconds and at the end, so a CI log or a redirected ``2>err`` shows it) or a
  callable, which gets a :class:`ProgressUpdate` at every step (a notebook widget, say).
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass
from typing import Callable, TextIO, Union

__all__ = ["logger", "ProgressUpdate", "ProgressLike", "Progress", "PLAIN_EVERY", "LIVE_EVERY",
           "PROGRESS_RECORD"]

#: the package's logger; nothing is printed unless the application configures logging
logger = logging.getLogger("flextopp")

#: seconds between two plain progress lines (stderr not a terminal) and two INFO records
PLAIN_EVERY = 5.0
#: seconds between two redraws of the live line on a terminal
LIVE_EVERY = 0.2
#: the attribute that marks a log record as a progress line's copy
PROGRESS_RECORD = {"flextopp_progress": True}


@dataclass(frozen=True)
class ProgressUpdate:
    """One step of long work: ``done`` of ``total`` items (cases, grids), ``failed`` of
    them not optimal, after ``elapsed`` seconds; ``text`` is the line a person reads."""

    task: str
    done: int
    total: int | None
    failed: int
    elapsed: float
    text: str
    final: bool = False


#: what ``progress=`` accepts
ProgressLike = Union[bool, Callable[[ProgressUpdate], object], None]


class Progress:
    """The progress of one task, shown as ``progress`` asks (see the module docstring)."""

    def __init__(self, task: str, total: int | None, progress: ProgressLike,
                 stream: TextIO | None = None) -> None:
        self.task, self.total = task, total
        self.callback = progress if callable(progress) else None
        self.stream = (stream or sys.stderr) if progress is True else None
        self.live = bool(self.stream is not None and getattr(self.stream, "isatty",
                                                             lambda: False)())
        self.start = time.monotonic()
        self.shown = self.logged = -float("inf")
        self.drawn = False
        self.done = self.failed = 0

    def _text(self, extra: str) -> str:
        ran, dt = self.done, time.monotonic() - self.start
        of = f"/{self.total}" if self.total is not None else ""
        rate = ran / dt if dt > 0 and ran else 0.0
        eta = ""
        if rate > 0 and self.total is not None and self.done < self.total:
            s = int(round((self.total - self.done) / rate))
            eta = f", ETA {s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
        return (f"{self.task}: {self.done}{of} done, {self.failed} not optimal"
                + (f", {rate:.2f}/s" if rate else "") + eta + (f"; {extra}" if extra else ""))

    def update(self, done: int, failed: int = 0, extra: str = "",
               final: bool = False) -> None:
        """``done`` items so far, ``failed`` of them not optimal."""
        self.done, self.failed = done, failed
        now = time.monotonic()
        text = self._text(extra)
        upd = ProgressUpdate(self.task, done, self.total, failed, now - self.start, text,
                             final)
        # (marked, so that a handler that shows the progress line itself can skip them)
        logger.debug(text, extra=PROGRESS_RECORD)
        if final or now - self.logged >= PLAIN_EVERY:
            self.logged = now
            logger.info(text, extra=PROGRESS_RECORD)
        if self.callback is not None:
            self.callback(upd)
        if self.stream is None:
            return
        every = LIVE_EVERY if self.live else PLAIN_EVERY
        if not final and now - self.shown < every:
            return
        self.shown = now
        if self.live:
            self.stream.write("\r[flextopp] " + text.ljust(70))
            self.drawn = True
        else:
            self.stream.write(f"[flextopp] {text}\n")
        self.stream.flush()

    def close(self, extra: str = "") -> None:
        """The last line (always shown), and the live line ended."""
        self.update(self.done, self.failed, extra, final=True)
        if self.live and self.drawn and self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()
