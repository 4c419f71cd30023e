"""Many plans at once: :func:`plan_many` on a Dask cluster (local or remote) or in-process,
one row per case in a Parquet table (:func:`read_results`); ``flextopp batch`` on the
command line (:mod:`flextopp.app.batch_cli`); what the workers run is
:mod:`flextopp.app.tasks`.  The format, the statuses and the failure semantics are in docs/batch.md.

How a batch runs:

* every case is validated (the case-file schema; sweeps expanded by
  :mod:`flextopp.app.sweep`) before anything is submitted; its id is a hash of its content
  (robot, path, bounds and plan tables), so the same command resumes a batch by skipping the
  ids already in the output;
* a task carries the case's description (its case-file table, a few hundred bytes), not the
  robot: the worker builds it, keeping the last :data:`ROBOT_CACHE_SIZE` robots per process;
* a task never raises: an invalid case, an exception, an infeasible or failed plan all
  become rows; with a per-case time limit the case runs in a child process of the worker
  that is stopped at the limit; a worker that dies is replaced by the scheduler and its case
  re-run (once on the local cluster, ``distributed.scheduler.allowed-failures`` times on a
  remote one), and then recorded as ``worker_lost``;
* finished rows are written every :data:`FLUSH_SECONDS` s (sooner when :data:`FLUSH_ROWS` are
  waiting), the whole table each time, to a temporary file renamed over the output: after
  Ctrl-C or a crash the output is a valid Parquet of what had finished.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import pickle
import signal
import threading
import uuid
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from ..core.constraints import Bounds, Method
from ..errors import InvalidInputError, import_extra
from ..path.states import PathState
from ..progress import Progress, ProgressLike, logger
from .child import close_children
from .store import (COLUMNS, FLUSH_ROWS, STATE_COLUMNS, STATUSES, Results,
                    read_results)
from .casefile import CaseFile, parse_data, read_case_data
from .schema import BuiltinRobotSpec, CaseSpec
from .sweep import Sweep, spec_states
from .tasks import (ROBOT_CACHE_SIZE, CaseTask, echo, execute, failure_row,
                    run_case)

if TYPE_CHECKING:  # pragma: no cover
    import pandas
    from ..model.robot import Robot
    from ..cases import BuiltinCase
    from ..result import Plan

__all__ = ["plan_many", "read_results", "prepare", "run_batch", "run_case", "execute", "echo",
           "Batch", "CaseTask", "BatchInterrupted", "STATUSES", "COLUMNS",
           "ROBOT_CACHE_SIZE", "FLUSH_SECONDS", "FLUSH_ROWS", "EXIT_NOT_ALL_OPTIMAL",
           "STATE_COLUMNS",
           "EXIT_INTERRUPTED"]

#: the output is rewritten when this many seconds or rows have passed since the last write
FLUSH_SECONDS = 2.0
#: without a client or a number of workers, a batch of at most this many cases to run plans
#: in this process: starting a local cluster costs seconds on a 2-core machine (a 4-case
#: batch: 13-15 s on 2 workers against 9 s in-process, docs/batch.md), so two workers pay
#: for their start only from a few dozen cases on
IN_PROCESS_MAX = 16
#: exit codes of ``flextopp batch`` besides 0 (all optimal) and 2 (invalid input)
EXIT_NOT_ALL_OPTIMAL = 6
EXIT_INTERRUPTED = 130



class BatchInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM in ``flextopp batch``) during a batch: the rows finished so far
    are in the output; the same call resumes."""

    def __init__(self, done: int, total: int, out: FsPath | None) -> None:
        self.done, self.total, self.out = done, total, out
        where = f" in {out}" if out is not None else ""
        super().__init__(f"interrupted: {done} of {total} cases{where}")


# =============================================================================== the cases
@dataclass(frozen=True)
class _Item:
    """One case of a batch, on the client: its row's case columns and its task."""

    index: int
    id: str
    source: str
    swept: Mapping[str, Any]
    robot: str
    method: str
    grid: int
    solver: str
    task: CaseTask
    #: the values of STATE_COLUMNS (the case's [start] and [end]; 0 for rest)
    states: tuple[float, ...] = (0.0,) * 6


@dataclass(frozen=True)
class Batch:
    """Validated cases ready to run (:func:`prepare`): their ids, swept values and tasks."""

    items: tuple[_Item, ...]
    sweep_keys: tuple[str, ...]          #: swept case keys (one column each), in order
    kinds: Mapping[str, str]             #: Arrow type of each swept column ("json": text)

    def __len__(self) -> int:
        return len(self.items)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(it.id for it in self.items)


def _digest(obj: object) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _content(data: Mapping[str, Any], base_dir: FsPath) -> dict[str, Any]:
    """What a case's id depends on: robot, path, bounds and plan (not the outputs), with a
    relative URDF resolved."""
    d = {k: v for k, v in data.items() if k not in ("output", "sweep")}
    robot = d.get("robot")
    if isinstance(robot, dict) and isinstance(robot.get("urdf"), str):
        urdf = FsPath(robot["urdf"])
        if not urdf.is_absolute():
            d["robot"] = {**robot, "urdf": str((base_dir / urdf).resolve())}
    return d


def _fingerprint(c: CaseFile) -> dict[str, Any]:
    """The content of a built case (robot, path sampled at 33 points, bounds, method,
    options) for its id."""
    s = np.linspace(0.0, 1.0, 33)
    r = c.robot

    def bound(b: Any) -> Any:
        return None if b is None else [np.asarray(b.lower).tolist(),
                                       np.asarray(b.upper).tolist(),
                                       None if b.s_table is None
                                       else np.asarray(b.s_table).tolist()]

    opts = asdict(c.options)
    opts["ipopt"] = dict(sorted((str(k), v) for k, v in dict(c.options.ipopt).items()))
    # nonlinear springs enter the id (the ids of linear robots' cases stay as they were)
    springs = [] if r.linear_springs else [[s.to_spec() for s in r.springs]]
    return {"robot": [r.name, r.source, r.joint_names, r.stiffness.tolist(),
                      r.motor_inertia.tolist(), r.gravity.tolist()] + springs,
            "path": [type(c.path).__name__, np.asarray(c.path(s, 0)).tolist(),
                     np.asarray(c.path(s, 1)).tolist()],
            "bounds": {f.name: bound(getattr(c.bounds, f.name)) for f in fields(Bounds)},
            "method": c.method.value, "extra": [q.value for q in c.extra], "options": opts,
            # only a case in motion has them (the ids of rest-to-rest cases stay as they were)
            **{w: list(st.derivatives()) for w, st in (("start", c.start), ("end", c.end))
               if st is not None and not st.is_rest},
            # and only a case with Cartesian or user constraints has them
            **({"constraints": [k.spec() for k in c.constraints]} if c.constraints else {})}


def _solver_label(requested: str) -> str:
    """The back end a row names before there is a plan: "local" and "global" start with
    IPOPT."""
    return "ipopt" if requested in ("local", "global") else requested


def _robot_label(spec: CaseSpec) -> str:
    r = spec.robot
    if isinstance(r, BuiltinRobotSpec):
        return r.builtin
    return r.name or FsPath(r.urdf).stem


@dataclass
class _Raw:
    """A case before its id: content for the id and the row's case columns."""

    content: Any
    source: str
    swept: dict[str, Any]
    robot: str
    method: str
    grid: int
    solver: str
    data: dict[str, Any] | None = None
    base_dir: FsPath = FsPath(".")
    case: CaseFile | None = None
    states: tuple[float, ...] = (0.0,) * 6


def _state_values(start: PathState | None, end: PathState | None) -> tuple[float, ...]:
    """The values of STATE_COLUMNS (rest: zeros)."""
    return tuple(v for st in (start, end)
                 for v in (PathState() if st is None else st).derivatives())


def _from_spec(spec: CaseSpec, data: dict[str, Any], base_dir: FsPath, source: str,
               swept: dict[str, Any], text: str = "") -> _Raw:
    start, end = spec_states(spec, text)
    return _Raw(_content(data, base_dir), source, swept, _robot_label(spec),
                Method.parse(spec.plan.method).name, int(getattr(spec.plan, "grid")),
                _solver_label(str(getattr(spec.plan, "solver"))), data=data,
                base_dir=base_dir, states=_state_values(start, end))


def _from_sweep(sw: Sweep) -> list[_Raw]:
    base_dir = FsPath(sw.base_dir).resolve()
    return [_from_spec(c.spec, c.data, base_dir, sw.source or "", c.swept)
            for c in sw.expand()]


def _from_data(data: Mapping[str, Any], base_dir: FsPath, source: str,
               text: str = "") -> list[_Raw]:
    if "sweep" in data:
        return _from_sweep(Sweep.from_data(data, base_dir=base_dir, source=source or None,
                                           text=text))
    plain = json.loads(json.dumps(dict(data), default=_not_json))
    spec = parse_data(plain, text=text, source=source or None)
    return [_from_spec(spec, plain, base_dir.resolve(), source, {}, text)]


def _not_json(v: object) -> object:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    raise InvalidInputError("case", f"a value of type {type(v).__name__} cannot be written "
                            "in a case file", value=repr(v)[:80])


def _from_case(c: CaseFile) -> _Raw:
    robot = replace(c.robot, _pool_cache={})      # no Pinocchio pools in the task
    case = replace(c, robot=robot)
    return _Raw(_fingerprint(c), "" if c.source is None else str(c.source), {}, c.robot.name,
                c.method.name, int(c.options.grid), _solver_label(c.options.solver),
                case=case, states=_state_values(c.start, c.end))


def _kind(values: Sequence[Any]) -> str:
    """The Arrow type of a swept column ("json": any other value, as JSON text)."""
    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return "bool"
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "int64"
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return "float64"
    if vals and all(isinstance(v, str) for v in vals):
        return "string"
    return "json"


def _stored(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == "json":
        return json.dumps(value, sort_keys=True)
    if kind == "float64":
        return float(value)
    return value


def prepare(cases: Any, *, time_limit: float | None = None,
            trajectories: str | os.PathLike[str] | None = None) -> Batch:
    """Validate and expand ``cases`` (see :func:`plan_many`) into a :class:`Batch`; raises
    :class:`~flextopp.errors.InvalidInputError` before anything runs."""
    if time_limit is not None and not (isinstance(time_limit, (int, float))
                                       and not isinstance(time_limit, bool)
                                       and math.isfinite(time_limit) and time_limit > 0):
        raise InvalidInputError("time_limit", "must be a positive number of seconds",
                                value=time_limit)
    if isinstance(cases, (Sweep, CaseFile, Mapping, str, os.PathLike)):
        cases = [cases]
    try:
        given = list(cases)
    except TypeError:
        raise InvalidInputError("cases", "expected case files, case-file tables, CaseFile "
                                "objects or a Sweep", value=type(cases).__name__) from None
    raws: list[_Raw] = []
    for i, c in enumerate(given):
        if isinstance(c, Sweep):
            raws += _from_sweep(c)
        elif isinstance(c, CaseFile):
            raws.append(_from_case(c))
        elif isinstance(c, Mapping):
            raws += _from_data(c, FsPath.cwd(), "")
        elif isinstance(c, (str, os.PathLike)):
            data, text = read_case_data(FsPath(c))
            raws += _from_data(data, FsPath(c).parent, str(c), text)
        else:
            raise InvalidInputError(f"cases[{i}]", "expected a case file, a case-file table "
                                    "(dict), a CaseFile or a Sweep", value=type(c).__name__)
    if not raws:
        raise InvalidInputError("cases", "no cases given")
    folder = None if trajectories is None else str(FsPath(trajectories).resolve())
    keys = tuple(dict.fromkeys(k for r in raws for k in r.swept))
    kinds = {k: _kind([r.swept.get(k) for r in raws]) for k in keys}
    seen: dict[str, int] = {}
    items = []
    for i, r in enumerate(raws):
        h = _digest(r.content)
        n = seen[h] = seen.get(h, 0) + 1
        cid = h if n == 1 else f"{h}-{n}"
        task = CaseTask(cid, r.data, str(r.base_dir), r.case, time_limit, folder)
        items.append(_Item(i, cid, r.source, {k: _stored(r.swept.get(k), kinds[k])
                                              for k in keys},
                           r.robot, r.method, r.grid, r.solver, task, r.states))
    return Batch(tuple(items), keys, kinds)


# =============================================================================== results
# =============================================================================== progress
class _Progress:
    """The batch's progress (:class:`flextopp.progress.Progress`): done/total, not optimal,
    rate and ETA, counted from the rows a resumed batch already had."""

    def __init__(self, total: int, done: int, failed: int, progress: ProgressLike) -> None:
        self.line = Progress("batch", total, progress)
        self.done, self.failed = done, failed
        self.line.update(done, failed)

    def update(self, status: str | None) -> None:
        self.done += 1
        self.failed += status != "optimal"
        self.line.update(self.done, self.failed)

    def close(self) -> None:
        self.line.close()


# =============================================================================== running
def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


@contextmanager
def _client(client: Any, workers: int | None) -> Iterator[Any]:
    """The given client, or one on a local cluster of ``workers`` processes (default: one
    per CPU) with one thread each, closed afterwards."""
    if client is not None:
        yield client
        return
    distributed = import_extra("distributed", "batch planning", "batch")
    import dask
    # a worker that dies re-runs its case once, then the case is recorded (docs/batch.md)
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = distributed.LocalCluster(n_workers=workers or _cpus(), threads_per_worker=1,
                                           processes=True, dashboard_address=None,
                                           silence_logs=logging.ERROR)
    try:
        own = distributed.Client(cluster)
        try:
            yield own
        finally:
            own.close()
    finally:
        cluster.close()


def _lost(fut: Any) -> dict[str, Any]:
    """The row of a task that returned no row (its worker died, it was cancelled ...)."""
    try:
        exc = fut.exception()
    except BaseException as e:  # CancelledError is a BaseException
        exc = e
    if exc is None:  # pragma: no cover - finished between two looks
        exc = RuntimeError(f"task ended with status {fut.status}")
    name = type(exc).__name__
    if name == "KilledWorker":
        last = getattr(getattr(exc, "last_worker", None), "address", "")
        return {"status": "worker_lost", "error_type": name, "worker": str(last or ""),
                "error_message": "the worker planning this case died, and so did the one "
                "that re-ran it (the scheduler gives up after "
                "distributed.scheduler.allowed-failures deaths)"}
    return failure_row("error", exc)


def _check_picklable(items: Sequence[_Item]) -> None:
    for it in items:
        if it.task.case is not None:
            try:
                pickle.dumps(it.task)
            except Exception as exc:
                raise InvalidInputError(f"cases[{it.index}]", f"this CaseFile cannot be sent "
                                        f"to a worker ({exc}); give the case as a case-file "
                                        "table or file instead") from None


class _Interrupt:
    """Ctrl-C during a batch, recorded: CasADi turns a KeyboardInterrupt raised inside
    IPOPT into a stopped solve (and a plan with a failed status), so the handler also sets
    ``hit``, and a row that arrives after it is dropped, not recorded.  Installed only over
    Python's default handler, in the main thread."""

    def __init__(self) -> None:
        self.hit = False
        self.previous: Any = None

    def __enter__(self) -> "_Interrupt":
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        self.hit = True
        raise KeyboardInterrupt

    def __exit__(self, *exc: object) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)

    def check(self) -> None:
        if self.hit:
            raise KeyboardInterrupt


def _run_dask(client: Any, items: Sequence[_Item], results: Results, prog: _Progress,
              task: Callable[[CaseTask], dict[str, Any]], stop: _Interrupt) -> None:
    from distributed import as_completed

    _check_picklable(items)
    token = uuid.uuid4().hex[:8]
    keys = [f"flextopp-case-{it.id}-{token}" for it in items]
    futures = client.map(task, [it.task for it in items], key=keys, retries=1, pure=False)
    pending = {f.key: (f, it) for f, it in zip(futures, items)}
    del futures                   # a future's result is released once its row is taken
    try:
        # results are fetched by the client's event loop as tasks finish (no round trip
        # per case from this thread), and taken here in batches
        done = as_completed([f for f, _ in pending.values()], with_results=True,
                            raise_errors=False)
        for group in done.batches():
            for fut, result in group:
                _, it = pending.pop(fut.key)
                row = result if fut.status == "finished" and isinstance(result, dict) \
                    else _lost(fut)
                stop.check()
                prog.update(results.add(it, row)["status"])
                fut.release()
            results.maybe_flush()
    finally:
        if pending:
            try:
                client.cancel([f for f, _ in pending.values()])
            except Exception:  # pragma: no cover - the scheduler may be gone already
                pass


def _run_serial(items: Sequence[_Item], results: Results, prog: _Progress,
                task: Callable[[CaseTask], dict[str, Any]], stop: _Interrupt) -> None:
    try:
        for it in items:
            row = task(it.task)
            stop.check()
            prog.update(results.add(it, row)["status"])
            results.maybe_flush()
    finally:
        close_children()


def run_batch(batch: Batch, *, client: Any = None, workers: int | None = None,
              out: str | os.PathLike[str] | None = None, progress: ProgressLike = False,
              flush_seconds: float = FLUSH_SECONDS,
              task: Callable[[CaseTask], dict[str, Any]] = execute) -> "pandas.DataFrame":
    """Run a prepared batch (see :func:`plan_many`); ``task`` is what each case runs
    (:func:`execute`; the benchmark passes :func:`echo`)."""
    if client is not None and workers is not None:
        raise InvalidInputError("workers", "give a client or a number of workers, not both",
                                value=workers)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 0):
        raise InvalidInputError("workers", "must be an integer >= 0 (0: in this process, "
                                "without Dask)", value=workers)
    import_extra("pandas", "batch results", "batch")
    path = None if out is None else FsPath(out)
    folder = batch.items[0].task.trajectories
    for key, p, what in (("out", path, "a file"), ("trajectories", folder, "a folder")):
        if p is not None and (FsPath(p).is_dir() if what == "a file"
                              else FsPath(p).exists() and not FsPath(p).is_dir()):
            raise InvalidInputError(key, f"must be {what}", value=str(p))
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    results = Results(batch, path, flush_seconds)
    resumed = results.resume()
    todo = [it for it in batch.items if it.id not in results.rows]
    if folder is not None:
        FsPath(folder).mkdir(parents=True, exist_ok=True)
    failed = sum(r["status"] != "optimal" for r in results.rows.values())
    results.flush()
    prog = _Progress(len(batch), resumed, failed, progress)
    try:
        with _Interrupt() as stop:
            serial = client is None and (workers == 0 or (workers is None
                                                          and len(todo) <= IN_PROCESS_MAX))
            logger.info("batch: %d cases, %d to run %s", len(batch), len(todo),
                        "in this process" if serial else "on a Dask cluster")
            if todo and serial:
                _run_serial(todo, results, prog, task, stop)
            elif todo:
                with _client(client, workers) as c:
                    _run_dask(c, todo, results, prog, task, stop)
    except KeyboardInterrupt:
        results.flush()
        prog.close()
        raise BatchInterrupted(len(results.rows), len(batch), path) from None
    results.flush()
    prog.close()
    return results.table().to_pandas()


def plan_many(cases: Any, *, client: Any = None, workers: int | None = None,
              time_limit: float | None = None,
              trajectories: str | os.PathLike[str] | None = None,
              out: str | os.PathLike[str] | None = None, progress: ProgressLike = False,
              flush_seconds: float = FLUSH_SECONDS) -> "pandas.DataFrame":
    """Plan many cases; one row per case, in the input order (columns: docs/batch.md).

    ``cases``: :class:`~flextopp.app.casefile.CaseFile` objects, case-file tables (dicts, a
    ``[sweep]`` table expanded), case files (paths), a :class:`~flextopp.app.sweep.Sweep`,
    or a list of any of these.  All are validated before anything runs (an invalid one
    raises :class:`~flextopp.errors.InvalidInputError`).

    Where: ``client`` (a ``distributed.Client``) runs the cases on its cluster; else
    ``workers`` = N > 0 starts a local cluster of N processes with one thread each;
    ``workers=0`` plans in this process, without Dask.  By default (neither given) a batch
    of at most IN_PROCESS_MAX cases left to run plans in this process, a larger one on a
    local cluster of one worker per CPU: starting that cluster costs seconds, more than a
    few cases gain from it.  The rows are the same (times and worker aside) either way.

    ``time_limit``: s of wall time per case (its row then has status ``time_limit``);
    ``trajectories``: a folder (reachable by the workers) for one NPZ per planned case,
    ``<id>.npz``; ``out``: the Parquet file, written every ``flush_seconds`` while the batch
    runs; if it exists, its rows of this batch are kept and not run again.  ``progress``:
    True for a progress line on stderr (live on a terminal, else a plain line every few
    seconds), or a callable that gets a :class:`flextopp.progress.ProgressUpdate` per case;
    the ``flextopp`` logger has the same records either way.  Ctrl-C raises
    :class:`BatchInterrupted` after writing the finished rows.
    """
    batch = prepare(cases, time_limit=time_limit, trajectories=trajectories)
    return run_batch(batch, client=client, workers=workers, out=out, progress=progress,
                     flush_seconds=flush_seconds)

