"""The results table of a batch: its columns, the rows as they arrive, resumption from a
table already written, the flushes (the whole table rewritten, a temporary file renamed
over it) and :func:`read_results`.  Columns: docs/batch.md.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any, Mapping

from ..core.quantities import Quantity
from ..errors import InvalidInputError, import_extra

if TYPE_CHECKING:  # pragma: no cover
    import pandas

__all__ = ["STATUSES", "COLUMNS", "STATE_COLUMNS", "FLUSH_ROWS", "Results", "read_results"]

#: statuses of a row: a plan's (:class:`flextopp.Status`) and the batch's own
STATUSES = ("optimal", "bound_exceeded", "infeasible", "iteration_limit", "time_limit",
            "solver_failure", "invalid_input", "error", "worker_lost")
#: the output is rewritten sooner when this many rows are waiting (see Results.maybe_flush)
FLUSH_ROWS = 50

_PEAKS = tuple(f"peak_{q.value}" for q in Quantity)
#: the columns before the swept values, and after (each case's swept values in between)
_HEAD = (("index", "int64"), ("id", "string"), ("source", "string"))
#: the boundary states of a case ([start], [end]; 0 for rest), one column per derivative
STATE_COLUMNS = tuple(f"{w}_{k}" for w in ("start", "end")
                      for k in ("s_dot", "s_ddot", "s_dddot"))
_TAIL = ((("robot", "string"), ("method", "string"), ("grid", "int64"), ("solver", "string"))
         + tuple((c, "float64") for c in STATE_COLUMNS)
         + (("status", "string"), ("T", "float64"), ("solve_seconds", "float64"),
            ("wall_seconds", "float64"), ("iterations", "int64"))
         + tuple((p, "float64") for p in _PEAKS)
         + (("worker", "string"), ("trajectory", "string"), ("error_type", "string"),
            ("error_message", "string")))
#: every fixed column (name, Arrow type)
COLUMNS = _HEAD + _TAIL
#: the columns a worker fills (the others come from the case, on the client)
_WORKER_COLUMNS = ("solver", "status", "T", "solve_seconds", "wall_seconds", "iterations",
                   *_PEAKS, "worker", "trajectory", "error_type", "error_message")


def _arrow_schema(batch: Any) -> Any:
    pa = import_extra("pyarrow", "batch results", "batch")
    types = {"int64": pa.int64(), "float64": pa.float64(), "string": pa.string(),
             "bool": pa.bool_(), "json": pa.string()}
    cols = ([(n, types[t]) for n, t in _HEAD] + [(k, types[batch.kinds[k]])
                                                 for k in batch.sweep_keys]
            + [(n, types[t]) for n, t in _TAIL])
    meta = {"flextopp": json.dumps({"sweep_keys": list(batch.sweep_keys),
                                    "json_columns": [k for k in batch.sweep_keys
                                                     if batch.kinds[k] == "json"],
                                    "statuses": list(STATUSES)})}
    return pa.schema(cols, metadata=meta)


def _case_columns(it: Any) -> dict[str, Any]:
    return {"index": it.index, "id": it.id, "source": it.source, **it.swept,
            "robot": it.robot, "method": it.method, "grid": it.grid, "solver": it.solver,
            **dict(zip(STATE_COLUMNS, it.states))}


def _empty_worker_columns() -> dict[str, Any]:
    row: dict[str, Any] = {k: None for k in _WORKER_COLUMNS}
    row.update(T=math.nan, solve_seconds=math.nan, wall_seconds=math.nan, iterations=0)
    row.update({p: math.nan for p in _PEAKS})
    return row


class Results:
    """A batch's rows, flushed to ``out`` (whole table, temporary file renamed over it)."""

    def __init__(self, batch: Any, out: FsPath | None, flush_seconds: float) -> None:
        self.batch, self.out, self.flush_seconds = batch, out, flush_seconds
        self.schema = _arrow_schema(batch)
        self.rows: dict[str, dict[str, Any]] = {}
        self.pending = 0
        self.last = time.monotonic()
        self.write_seconds = 0.0

    def resume(self) -> int:
        """Rows of this batch already in ``out`` (they are not run again)."""
        if self.out is None or not self.out.exists():
            return 0
        if self.out.is_dir():
            raise InvalidInputError("out", "must be a file", value=str(self.out))
        pq = import_extra("pyarrow.parquet", "batch results", "batch")
        try:
            old = pq.read_table(self.out).to_pylist()
        except Exception as exc:
            raise InvalidInputError("out", f"exists but is not a Parquet file ({exc}); give "
                                    "another output or delete it", value=str(self.out)
                                    ) from None
        if old and "id" not in old[0]:
            raise InvalidInputError("out", "exists but is not a flextopp results table (no "
                                    "id column); give another output or delete it",
                                    value=str(self.out))
        by_id = {it.id: it for it in self.batch.items}
        foreign = [r["id"] for r in old if r.get("id") not in by_id]
        if foreign:
            raise InvalidInputError("out", f"holds {len(foreign)} rows that are not cases "
                                    "of this batch (another batch?); give another output or "
                                    "delete it", value=str(self.out))
        names = set(self.schema.names)
        for r in old:
            it = by_id[r["id"]]
            row = _empty_worker_columns()
            row.update({k: v for k, v in r.items() if k in names})
            row.update(_case_columns(it))
            self.rows[it.id] = row
        return len(self.rows)

    def add(self, it: Any, worker_row: Mapping[str, Any]) -> dict[str, Any]:
        row = _empty_worker_columns()
        row.update({k: v for k, v in worker_row.items() if k in _WORKER_COLUMNS})
        row.update(_case_columns(it))
        if not row.get("solver"):
            row["solver"] = it.solver
        self.rows[it.id] = row
        self.pending += 1
        return row

    def table(self) -> Any:
        pa = import_extra("pyarrow", "batch results", "batch")
        rows = sorted(self.rows.values(), key=lambda r: r["index"])
        return pa.Table.from_pylist(rows, schema=self.schema)

    def maybe_flush(self) -> None:
        """Write if ``flush_seconds`` have passed, or :data:`FLUSH_ROWS` rows are waiting and
        a tenth of that; never sooner than 10 times the last write took (the table is
        rewritten whole: writing stays below ~10 % of the client's time, however long)."""
        since = time.monotonic() - self.last
        floor = 10 * self.write_seconds
        if self.pending and (since >= max(self.flush_seconds, floor)
                             or self.pending >= FLUSH_ROWS
                             and since >= max(self.flush_seconds / 10, floor)):
            self.flush()

    def flush(self) -> None:
        self.last = time.monotonic()
        self.pending = 0
        if self.out is None:
            return
        pq = import_extra("pyarrow.parquet", "batch results", "batch")
        tmp = self.out.with_name(f".{self.out.name}.{os.getpid()}.tmp")
        t0 = time.perf_counter()
        try:
            pq.write_table(self.table(), tmp)
            os.replace(tmp, self.out)
        finally:
            if tmp.exists():
                tmp.unlink()
        self.write_seconds = time.perf_counter() - t0


def read_results(path: str | os.PathLike[str]) -> "pandas.DataFrame":
    """A results table written by :func:`plan_many` / ``flextopp batch`` as a pandas
    DataFrame, one row per case in the batch's order (columns: docs/batch.md)."""
    pq = import_extra("pyarrow.parquet", "batch results", "batch")
    import_extra("pandas", "batch results", "batch")
    p = FsPath(path)
    if not p.is_file():
        raise InvalidInputError("results", "file not found", value=str(p))
    try:
        table = pq.read_table(p)
    except Exception as exc:
        raise InvalidInputError("results", f"not a Parquet file ({exc})", value=str(p)
                                ) from None
    df = table.to_pandas()
    if "index" in df.columns:
        df = df.sort_values("index", kind="stable").reset_index(drop=True)
    return df
