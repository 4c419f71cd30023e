"""Planner timings side by side in one run (alternating, medians, BLAS threads pinned to
one): whole plan() with the banded solver and with IPOPT, R (velocity and acceleration
bounds) against toppra at N = 150 and 1000, the jerk-limited straight path against Ruckig,
the command line's whole process, and the convergence of T with N.  Writes
docs/bench/planners.md.

    python bench/bench_planners.py [REPEAT]      (default 5)
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
from threadpoolctl import threadpool_limits

import flextopp as ft
from common import write_section

ROOT = Path(__file__).resolve().parent.parent


def alternate(fns: dict[str, Callable[[], object]], repeat: int) -> dict[str, float]:
    """Median wall time of each function, run alternately ``repeat`` times (after one
    warm-up run each)."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(repeat):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}


def toppra_kinematic(path: ft.Path, bounds: ft.Bounds, N: int, sd0: float = 0.0,
                     sd1: float = 0.0) -> float:
    """toppra with the same link velocity and acceleration bounds on N + 1 points, from path
    speed sd0 to sd1 (rest to rest by default)."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint
    ta.setup_logging("WARNING")
    s = np.linspace(0, 1, 11)
    tpath = ta.SplineInterpolator(s, path(s))          # the built-in paths are straight
    v, a = bounds.link_velocity, bounds.link_acceleration
    cons = [constraint.JointVelocityConstraint(np.column_stack([v.lower, v.upper])),
            constraint.JointAccelerationConstraint(np.column_stack([a.lower, a.upper]))]
    inst = algo.TOPPRA(cons, tpath, gridpoints=np.linspace(0, 1, N + 1),
                       parametrizer="ParametrizeConstAccel")
    return float(inst.compute_trajectory(sd0, sd1).duration)


def main(repeat: int = 5) -> None:
    lines = ["# Planner benchmarks", "",
             f"`python bench/bench_planners.py {repeat}` on this 2-core machine: every "
             f"comparison runs its contenders alternately, {repeat} times after a warm-up, "
             "in one process with BLAS pinned to one thread; figures are medians.", ""]
    lines += ["## Whole `plan()` (checks, solve, refinement, dense verification; warm "
              "process)", "",
              "| case | method | N | T [s] | banded [s] | IPOPT [s] | ratio | banded, with "
              "accuracy estimate [s] | verification share |",
              "|---|---|---|---|---|---|---|---|---|"]
    cases = (("qb-2dof", "r"), ("qb-2dof", "ic"), ("qb-2dof", "ed"),
             ("qb-2dof-vertical", "ed"), ("panda-sea", "ed"))
    with threadpool_limits(1):
        for name, m in cases:
            c = ft.load_case(name)
            opts = {"banded": ft.PlanOptions(accuracy=False),
                    "ipopt": ft.PlanOptions(accuracy=False, solver="ipopt"),
                    "banded+acc": ft.PlanOptions()}
            res = alternate({k: (lambda o=o: ft.plan(c.robot, c.path, c.bounds, m, options=o))
                             for k, o in opts.items()}, repeat)
            p = ft.plan(c.robot, c.path, c.bounds, m, options=opts["banded"])
            assert p.b is not None
            t_ver = alternate({"v": lambda: p.verify()}, repeat)["v"]
            lines.append(f"| {name} | {m.upper()} | 150 | {p.duration:.6f} | "
                         f"{res['banded']:.3f} | {res['ipopt']:.3f} | "
                         f"{res['ipopt'] / res['banded']:.1f}x | {res['banded+acc']:.3f} | "
                         f"{t_ver / res['banded']:.0%} |")

        lines += ["", "## R (link velocity and acceleration) against toppra at equal N", "",
                  "| case | N | flextopp T [s] | toppra T [s] | flextopp plan() [s] | toppra "
                  "[s] | flextopp / toppra |", "|---|---|---|---|---|---|---|"]
        for name in ("qb-2dof-vertical", "panda-sea"):
            c = ft.load_case(name)
            kin = ft.Bounds(link_velocity=c.bounds.link_velocity,
                            link_acceleration=c.bounds.link_acceleration)
            for N in (150, 1000):
                o = ft.PlanOptions(grid=N, accuracy=False)
                res = alternate({"f": lambda: ft.plan(c.robot, c.path, kin, "r", options=o),
                                 "t": lambda: toppra_kinematic(c.path, kin, N)}, repeat)
                T_f = ft.plan(c.robot, c.path, kin, "r", options=o).duration
                T_t = toppra_kinematic(c.path, kin, N)
                lines.append(f"| {name} | {N} | {T_f:.6f} | {T_t:.6f} | {res['f']:.4f} | "
                             f"{res['t']:.4f} | {res['f'] / res['t']:.2f} |")

        from ruckig import InputParameter, Result, Ruckig, Trajectory
        inp = InputParameter(1)
        inp.current_position, inp.target_position = [-np.pi / 4], [np.pi / 4]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [6.0], [50.0], [400.0]
        traj = Trajectory(1)
        assert Ruckig(1).calculate(inp, traj) == Result.Working
        c = ft.load_case("qb-2dof")
        jb = ft.Bounds(link_velocity=ft.Bound.symmetric(6.0),
                       link_acceleration=ft.Bound.symmetric(50.0),
                       link_jerk=ft.Bound.symmetric(400.0))
        o = ft.PlanOptions(accuracy=False)
        t_j = alternate({"j": lambda: ft.plan(c.robot, c.path, jb, "bounds", options=o)},
                        repeat)["j"]
        pj = ft.plan(c.robot, c.path, jb, "bounds", options=o)
        lines += ["", "## Jerk-limited straight path (velocity, acceleration, jerk) against "
                  "Ruckig", "",
                  f"qb-2dof, N = 150: T = {pj.duration:.6f} s, Ruckig {traj.duration:.6f} s "
                  f"({(pj.duration - traj.duration) / traj.duration:+.2e} relative); "
                  f"whole plan() {t_j:.3f} s ({pj.solver})."]

    lines += ["", "## Command line, whole process (`flextopp plan --robot NAME --method ed`)",
              "", "The installed command against the same command line run by "
              "`python -c \"...; sys.exit(main(sys.argv[1:]))\"` (cli.main with the cycle "
              "collector on and the interpreter's teardown at exit, as the command ran "
              "before), alternating, 5 rounds each; medians.", "",
              "| robot | solver | median wall [s] | interpreter's exit [s] | ratio |",
              "|---|---|---|---|---|"]
    exe = str(Path(sys.executable).parent / "flextopp")
    plain = [sys.executable, "-c", "import sys; from flextopp.app.cli import main; "
             "sys.exit(main(sys.argv[1:]))"]
    for name in ("qb-2dof", "panda-sea"):
        for solver in ("banded", "ipopt"):
            args = ["plan", "--robot", name, "--method", "ed", "--solver", solver]
            ts: dict[str, list[float]] = {"entry": [], "plain": []}
            for _ in range(5):
                for key, cmd in (("entry", [exe]), ("plain", plain)):
                    t = time.perf_counter()
                    subprocess.run(cmd + args, capture_output=True, check=False)
                    ts[key].append(time.perf_counter() - t)
            e, q = statistics.median(ts["entry"]), statistics.median(ts["plain"])
            lines.append(f"| {name} | {solver} | {e:.2f} | {q:.2f} | {e / q:.2f} |")
    # the start of a process: `import flextopp` (lazy) and the command line's imports
    for what in ("flextopp", "flextopp.app.cli"):
        ts = []
        for _ in range(5):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", f"import {what}"], check=True)
            ts.append(time.perf_counter() - t)
        lines.append(f"| `python -c 'import {what}'` | - | {statistics.median(ts):.2f} | - | - |")

    lines += ["", "## Convergence of T with N (ED, banded)", "",
              "| case | N | T [s] | (T - T_finest) / T_finest | duration_error / T |",
              "|---|---|---|---|---|"]
    with threadpool_limits(1):
        for name in ("qb-2dof", "qb-2dof-vertical", "panda-sea"):
            c = ft.load_case(name)
            Ns = (50, 100, 150, 300, 600, 1200)
            ps = {N: ft.plan(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=N))
                  for N in Ns}
            ref = ps[Ns[-1]].duration
            for N in Ns:
                e = ps[N].duration_error
                est = "-" if e is None else f"{e / ps[N].duration:.2e}"
                lines.append(f"| {name} | {N} | {ps[N].duration:.6f} | "
                             f"{(ps[N].duration - ref) / ref:+.2e} | {est} |")
    write_section("planners", lines)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
