"""``flextopp batch``: the command line of :mod:`flextopp.app.batch` (cases from case files
and sweeps, the summary, resuming, Ctrl-C and SIGTERM)."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any


from ..errors import InvalidInputError, import_extra
from .store import STATUSES, Results
from .casefile import read_case_data
from .sweep import Sweep
from .batch import (EXIT_INTERRUPTED, EXIT_NOT_ALL_OPTIMAL, FLUSH_SECONDS, Batch,
                    BatchInterrupted, prepare, run_batch)

if TYPE_CHECKING:  # pragma: no cover
    import pandas
    from ..model.robot import Robot
    from ..cases import BuiltinCase
    from ..result import Plan

__all__ = ["main_batch"]


# =============================================================================== the CLI
def _cli_cases(args: argparse.Namespace) -> list[Any]:
    files = [FsPath(c) for c in args.cases]
    if args.sweep is None:
        if not files:
            raise InvalidInputError("CASES", "give case files, or --sweep SWEEP.toml")
        return [str(f) for f in files]
    sw = Sweep.from_file(args.sweep)
    if not files:
        if not sw.has_base:
            raise InvalidInputError("--sweep", "the sweep file has no base case (no [robot] "
                                    "table); give CASES to sweep", value=args.sweep)
        return [sw]
    if sw.has_base:
        raise InvalidInputError("--sweep", "the sweep file has a base case of its own; give "
                                "no CASES, or keep only its [sweep] table", value=args.sweep)
    out: list[Any] = []
    for f in files:
        data, text = read_case_data(f)
        if "sweep" in data:
            raise InvalidInputError(f"{f}", "has a [sweep] table and --sweep is given; give "
                                    "the sweep in one place")
        out.append(sw.with_base(data, base_dir=f.parent, source=str(f), text=text))
    return out


def _plot_axis(batch: Batch) -> str:
    numeric = [k for k in batch.sweep_keys if batch.kinds[k] in ("int64", "float64")]
    if not numeric:
        raise InvalidInputError("--plot", "needs a sweep with a numeric key (e.g. "
                                "robot.stiffness_scale) to put on the x axis")
    return "robot.stiffness_scale" if "robot.stiffness_scale" in numeric else numeric[0]


def _summary(df: Any, batch: Batch, resumed: int, out: FsPath) -> list[str]:
    counts = df["status"].value_counts()
    parts = [f"{int(counts[s])} {s}" for s in STATUSES if s in counts]
    lines = [f"{len(df)} cases ({len(df) - resumed} planned now, {resumed} from {out}): "
             + ", ".join(parts)]
    if len(df) <= 40:
        cols = ["id", *batch.sweep_keys, "method", "status", "T", "peak_motor_torque",
                "peak_motor_velocity"]
        show = df[cols].copy()
        lines += ["  " + ln for ln in show.to_string(index=False, float_format=lambda x:
                                                    f"{x:.5g}").splitlines()]
    return lines


def main_batch(args: argparse.Namespace) -> int:
    """``flextopp batch`` (see :func:`flextopp.app.cli.build_parser`)."""
    if args.scheduler is not None and args.workers is not None:
        raise InvalidInputError("--workers", "give --scheduler or --workers, not both",
                                value=args.workers)
    for key, v in (("--time-limit", args.time_limit), ("--flush-seconds", args.flush_seconds)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InvalidInputError(key, "must be a positive number of seconds", value=v)
    flush = FLUSH_SECONDS if args.flush_seconds is None else args.flush_seconds
    batch = prepare(_cli_cases(args), time_limit=args.time_limit,
                    trajectories=args.trajectories)
    x = None
    if args.plot:
        x = _plot_axis(batch)
        import_extra("matplotlib", "figures", "plots")
    out = FsPath(args.out)
    resumed = _resumable(batch, out)        # (an output of another batch: exit 2 here)
    client = None
    if args.scheduler is not None:
        distributed = import_extra("distributed", "batch planning", "batch")
        try:
            client = distributed.Client(args.scheduler, timeout=15)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InvalidInputError("--scheduler", f"cannot connect ({exc})",
                                    value=args.scheduler) from None
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        df = run_batch(batch, client=client, workers=args.workers, out=out,
                       progress=not args.quiet, flush_seconds=flush)
    except BatchInterrupted as exc:
        print(f"flextopp: {exc}; run the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGTERM, previous)
        if client is not None:
            client.close()
    for line in _summary(df, batch, resumed, out):
        print(line)
    print(f"wrote {out}")
    if args.plot:
        from ..io.plots import plot_sweep
        assert x is not None
        others = [k for k in batch.sweep_keys if k != x and k != "plan.method"]
        robots = ", ".join(dict.fromkeys(df["robot"]))
        plot_sweep(df, args.plot, x=x, by=["method", *others],
                   title=f"{robots}: T and dense peaks against {x} ({len(df)} cases; "
                   "filled: optimal, hollow: over a bound, x: no plan)")
        print(f"wrote plot: {args.plot}")
    return 0 if bool((df["status"] == "optimal").all()) else EXIT_NOT_ALL_OPTIMAL


def _resumable(batch: Batch, out: FsPath) -> int:
    """How many cases of ``batch`` ``out`` holds already (raises if it holds others)."""
    return Results(batch, out, FLUSH_SECONDS).resume()


def _raise_interrupt(signum: int, frame: Any) -> None:
    """SIGTERM: as Ctrl-C (through the batch's SIGINT handler, see :class:`_Interrupt`)."""
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):
        handler(signal.SIGINT, frame)
    raise KeyboardInterrupt


