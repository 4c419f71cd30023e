"""Batch planning on Dask (flextopp.app.batch): (a) the engine's per-case overhead with a
trivial task submitted the same way as a case (submit, serialize, collect, rows, Parquet
flushes), (b) the throughput of qb-2dof ED cases (a stiffness x bound-scale sweep) in-process
vs a local cluster of 1 and 2 workers, and the parallel efficiency.  Writes
docs/bench/batch.md.

    cd bench && ../.venv/bin/python bench_batch.py                 # 20 cases (modest)
    cd bench && ../.venv/bin/python bench_batch.py --cases 1000    # docs/bench/batch_1000.md
    cd bench && ../.venv/bin/python bench_batch.py --cases 1000 --configs 0,2   # no 1 worker
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import dask
import distributed
import numpy as np
import pandas as pd

from flextopp.app import batch as fb
from flextopp.app.sweep import Sweep
from common import write_section

TIMES_AND_WORKER = ["solve_seconds", "wall_seconds", "worker"]


def sweep(n_cases: int, grid: int, offset: float = 0.0) -> Sweep:
    """About ``n_cases`` ED cases on qb-2dof: K scales x motor-torque bound scales."""
    n_k = max(1, round(math.sqrt(n_cases * 1.5)))
    n_b = max(1, math.ceil(n_cases / n_k))
    k = np.round(np.geomspace(0.5, 2.0, n_k) * (1 + offset), 6).tolist()
    tau = np.round(3.0 * np.linspace(0.8, 1.2, n_b), 6).tolist()
    return Sweep(base={"robot": {"builtin": "qb-2dof"}, "plan": {"method": "ed",
                                                                 "grid": grid}},
                 axes={"robot.stiffness_scale": k, "bounds.motor_torque": tau})


def local_client(workers: int) -> tuple[distributed.LocalCluster, distributed.Client, float]:
    t0 = time.perf_counter()
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                           processes=True, dashboard_address=None,
                                           silence_logs=logging.ERROR)
    client = distributed.Client(cluster)
    return cluster, client, time.perf_counter() - t0


def timed(fn) -> tuple[pd.DataFrame, float]:
    t0 = time.perf_counter()
    df = fn()
    return df, time.perf_counter() - t0


def overhead(n: int, tmp: Path) -> list[str]:
    """(a): wall time per trivial case, cluster already running, Parquet written."""
    batch = fb.prepare(sweep(n, 20))
    lines = ["## (a) Per-case overhead of the engine (trivial task)", "",
             f"{len(batch)} cases, each a task that returns a row at once "
             "(`flextopp.app.batch.echo`), submitted and collected exactly as a planning "
             "case (`client.map` of the case descriptions, `as_completed`, one row each, "
             "Parquet rewritten as the batch runs). Wall time of `run_batch` / cases; the "
             "cluster is started before the clock.", "",
             "| where | per case | cases/s | cluster start |", "|---|---|---|---|"]
    _, dt = timed(lambda: fb.run_batch(batch, workers=0, out=tmp / "o0.parquet",
                                       task=fb.echo))
    lines.append(f"| in-process (`--workers 0`) | {1e3 * dt / len(batch):.2f} ms | "
                 f"{len(batch) / dt:.0f} | - |")
    for w in (1, 2):
        cluster, client, start = local_client(w)
        try:
            fb.run_batch(fb.prepare(sweep(2 * w, 20, offset=0.5)), client=client,
                         task=fb.echo)                      # connections, imports
            _, dt = timed(lambda: fb.run_batch(batch, client=client,
                                               out=tmp / f"o{w}.parquet", task=fb.echo))
        finally:
            client.close()
            cluster.close()
        lines.append(f"| local cluster, {w} worker{'s' * (w > 1)} | "
                     f"{1e3 * dt / len(batch):.2f} ms | {len(batch) / dt:.0f} | {start:.1f} s |")
    t0 = time.perf_counter()
    res = fb.read_results(tmp / "o2.parquet")
    import pyarrow as pa
    import pyarrow.parquet as pq
    table = pa.Table.from_pandas(res, preserve_index=False)
    t1 = time.perf_counter()
    for _ in range(5):
        pq.write_table(table, tmp / "w.parquet")
    write = (time.perf_counter() - t1) / 5
    lines += ["", f"One rewrite of the {len(res)}-row table: {1e3 * write:.1f} ms (read "
              f"{1e3 * (t1 - t0):.1f} ms); the output is rewritten at most every "
              f"{fb.FLUSH_SECONDS / 10:g} s.", ""]
    return lines


def _run(batch: fb.Batch, warm: fb.Batch, workers: int, tmp: Path
         ) -> tuple[pd.DataFrame, float]:
    """Wall time of ``batch`` in-process (0) or on a local cluster of ``workers``, after
    ``warm`` (imports, robot and solver caches in every process)."""
    if workers == 0:
        fb.run_batch(warm, workers=0)
        return timed(lambda: fb.run_batch(batch, workers=0, out=tmp / "t0.parquet"))
    cluster, client, _ = local_client(workers)
    try:
        fb.run_batch(warm, client=client)
        return timed(lambda: fb.run_batch(batch, client=client,
                                          out=tmp / f"t{workers}.parquet"))
    finally:
        client.close()
        cluster.close()


def throughput(n: int, grid: int, configs: list[int], tmp: Path) -> list[str]:
    """(b): ED cases per second in-process (0) and on local clusters of 1 and 2 workers."""
    batch = fb.prepare(sweep(n, grid))
    warm = fb.prepare(sweep(4, grid, offset=0.37))      # other K: no result is reused
    lines = [f"## (b) Throughput: {len(batch)} qb-2dof ED cases, N = {grid}", "",
             "A sweep of `robot.stiffness_scale` (0.5 to 2, geometric) x "
             "`bounds.motor_torque` (2.4 to 3.6 N·m). Every configuration first plans 4 "
             "other cases (imports, robot and solver caches warm in every process), then "
             "the batch; cluster start-up is not in the rate. *case wall*: the mean wall time "
             "of one case on its worker; *busy*: the workers' time spent in cases / (workers "
             "x wall): below 100 % the engine leaves workers idle, at 100 % a lower rate "
             "means the cases themselves ran slower (other jobs on the 2 cores).", "",
             "| where | wall | cases/s | per case | case wall | busy | efficiency |",
             "|---|---|---|---|---|---|---|"]
    frames, walls = {}, {}
    for w in configs:
        frames[w], walls[w] = _run(batch, warm, w, tmp)
        rate = len(batch) / walls[w]
        where = "in-process" if w == 0 else f"local cluster, {w} worker{'s' * (w > 1)}"
        eff = ("(reference)" if w == 0 else
               f"{100 * rate * walls[0] / (w * len(batch)):.0f} % of {w} x in-process"
               if 0 in walls else "-")
        busy = frames[w]["wall_seconds"].sum() / (max(w, 1) * walls[w])
        lines.append(f"| {where} | {walls[w]:.1f} s | {rate:.2f} | "
                     f"{walls[w] / len(batch):.3f} s | {frames[w]['wall_seconds'].mean():.3f} s "
                     f"| {100 * busy:.0f} % | {eff} |")
    ref = frames[configs[0]]
    diffs = []
    for w, f in frames.items():
        a, b = ref.drop(columns=TIMES_AND_WORKER), f.drop(columns=TIMES_AND_WORKER)
        if not a.equals(b):
            cols = [c for c in a.columns if not a[c].equals(b[c])]
            rows = int((a[cols].ne(b[cols]) & ~(a[cols].isna() & b[cols].isna())).any(axis=1)
                       .sum())
            t = float(np.nanmax(np.abs(a["T"] - b["T"]) / a["T"]))
            diffs.append(f"{w}: {rows} rows differ in {', '.join(cols)} (max rel. T "
                         f"difference {t:.1e})")
    same = not diffs
    statuses = ", ".join(f"{v} {k}" for k, v in ref["status"].value_counts().items())
    solvers = ", ".join(sorted(set(ref["solver"])))
    lines += ["", f"Statuses: {statuses}; solver: {solvers}. Rows identical (times and "
              f"worker aside) in the {len(frames)} runs: "
              f"{'yes' if same else 'NO (' + '; '.join(diffs) + ')'}."]
    if 0 in walls:
        share = ref["solve_seconds"].sum() / walls[0]
        lines[-1] += (f" In-process, the solves are {100 * share:.0f} % of the wall time (the "
                      "rest: transcription, verification-driven refinement and the dense "
                      "check, robot builds).")
    lines.append("")
    if 2 in walls:
        rate2 = len(batch) / walls[2]
        eff2 = (f"measured {100 * rate2 * walls[0] / (2 * len(batch)):.0f} %" if 0 in walls
                else "not measured in this run")
        lines += [f"Targets: parallel efficiency >= 80 % on 2 workers ({eff2}); 1,000 such "
                  f"cases in <= 60 s on 2 workers ("
                  + (f"this run, {len(batch)} cases: {walls[2]:.0f} s" if len(batch) >= 1000
                     else f"at the measured rate: {1000 / rate2:.0f} s") + ").", ""]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20, help="ED cases in (b) (default 20; "
                    "the issue's target is about 1000)")
    ap.add_argument("--grid", type=int, default=150, help="grid N of the ED cases")
    ap.add_argument("--trivial", type=int, default=1000, help="trivial cases in (a)")
    ap.add_argument("--configs", default="0,1,2", help="comma list of the runs of (b): 0 "
                    "in-process, N a local cluster of N workers (default 0,1,2)")
    args = ap.parse_args()
    configs = [int(c) for c in args.configs.split(",")]
    load = os.getloadavg()
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        lines = ["# Batch planning on Dask (`bench/bench_batch.py`)", "",
                 f"`cd bench && ../.venv/bin/python bench_batch.py --cases {args.cases} "
                 f"--configs {args.configs}` on "
                 f"{os.cpu_count()} cores ({platform.processor() or platform.machine()}), "
                 f"shared with other jobs: load average {load[0]:.1f} at the start; "
                 f"dask/distributed {distributed.__version__}.", ""]
        lines += overhead(args.trivial, tmp)
        lines += throughput(args.cases, args.grid, configs, tmp)
    end = os.getloadavg()
    lines += [f"Load average at the end: {end[0]:.1f}; the benchmark took "
              f"{time.perf_counter() - t_start:.0f} s.", ""]
    # the default size rewrites docs/bench/batch.md; another size its own file
    write_section("batch" if args.cases == 20 else f"batch_{args.cases}", lines)


if __name__ == "__main__":
    main()
