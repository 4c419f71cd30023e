"""Randomized robustness benchmark: seeded random C^4 paths over the three built-in robots,
every method, grids 50/100/150, each bound's half-width scaled by a random factor in
[0.3, 3].  Reports outcome counts (target: every case optimal, infeasible or rejected as
invalid input, none at a limit or failure), the worst dense peak of the optimal plans
(<= 1 + 1e-3), the contract's price in time and iterations against the old one (5e-3)
and at 1e-5, T of the R cases against toppra's converged optimum, the regularity check on
300 paths through random waypoints (refusals against the smallest |q'|), T against a
converged reference (a grid 8x finer) on every REF_EVERY-th
optimal case, the share of plans the banded solver returned without IPOPT (target
>= 99 %; the cases IPOPT solved are listed), the plan times and iterations, per robot
and method against the built-in case (target: p90 <= 3x its time), and the five slowest
cases.  Writes docs/bench/robustness.md.

    python bench/bench_robustness.py [CASES]     (default 300)
    python bench/bench_robustness.py --case K [--verbose]

``--case K`` plans only case K of the seeded sequence (the same path, bounds, method and
grid as in the full run) and prints its outcome, solver, iterations and time; ``--verbose``
also prints the banded solver's iteration log.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import flextopp as ft
from common import write_section
from flextopp.transcription.screening import check_path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from oracles import toppra_r  # noqa: E402 - the test oracles: toppra on the same path


def toppra_reference(c: ft.BuiltinCase, path: ft.SplinePath, bounds: ft.Bounds
                     ) -> float | None:
    """The converged R optimum: toppra (first order in its grid) on the path itself at 4000
    and 8000 intervals, Richardson-extrapolated; None if toppra fails."""
    try:
        t4, t8 = (toppra_r(c.robot, path, bounds, n, exact=True) for n in (4000, 8000))
    except Exception:  # noqa: BLE001 - toppra's own failures (an infeasible start, say)
        return None
    return 2.0 * t8 - t4 if np.isfinite(t4) and np.isfinite(t8) else None


def old_check_refuses(path: ft.SplinePath, N: int) -> bool:
    """The check before: the tangent turning by more than 90 degrees between two of 8 N
    samples, or |q'| below 1e-8 of its largest value on them."""
    d = np.asarray(path(np.linspace(0.0, 1.0, 8 * N + 1), 1))
    norm = np.linalg.norm(d, axis=1)
    return bool(np.any(norm < 1e-8 * norm.max())
                or np.any(np.einsum("ij,ij->i", d[:-1], d[1:]) < 0))


def regularity_campaign(cases: dict[str, ft.BuiltinCase]) -> list[str]:
    """Paths through 9 waypoints drawn uniformly within +-0.5 rad of each robot's reference
    start: the refusals of the check against the smallest |q'| on 200,001 points."""
    rng = np.random.default_rng(SEED + 1)
    names = list(METHODS)
    s = np.linspace(0.0, 1.0, 200_001)
    refused, old, false_new, ratios = 0, 0, 0, []
    regular = 0
    for k in range(REGULARITY_PATHS):
        c = cases[names[k % len(names)]]
        q0 = c.path(np.array([0.0]))[0]
        path = ft.SplinePath(q0[None] + rng.uniform(-0.5, 0.5, size=(9, c.robot.n)))
        sp = np.linalg.norm(path(s, 1), axis=1)
        ratio = float(sp.min() / sp.max())
        is_regular = ratio >= 1e-3
        regular += is_regular
        old += old_check_refuses(path, 150)
        try:
            check_path(c.robot, path, 150, joint_limits=False)
        except ft.PathError:
            refused += 1
            ratios.append(ratio)
            false_new += is_regular
    return ["", f"## Path regularity ({REGULARITY_PATHS} paths)", "",
            f"Degree-7 splines through 9 waypoints uniform within +-0.5 rad of each robot's "
            f"reference start (seed {SEED + 1}); regular: smallest |q'| on 200,001 points "
            f">= 1e-3 of its largest ({regular} paths).", "",
            "| check | refused | of them regular |", "|---|---|---|",
            f"| before (tangent turns > 90 deg between 8 N samples) | {old} | - |",
            f"| now (|q'| vanishes between samples) | {refused} | {false_new} |", "",
            "Smallest |q'| / max of the refused paths: "
            + (", ".join(f"{r:.1e}" for r in sorted(ratios)) if ratios else "none") + "."]

SEED = 2026
REF_EVERY = 10
#: the dense contract (PlanOptions' default) and the one before it
TOL, OLD_TOL = 1e-3, 5e-3
#: every FINEST_EVERY-th case also at the tightest accepted contract, 1e-5
FINEST_EVERY = 5
#: the regularity campaign: paths through uniformly random waypoints
REGULARITY_PATHS = 300
METHODS = {"qb-2dof": ("r", "ic", "ed", "bounds"), "qb-2dof-vertical": ("r", "ic", "ed"),
           "panda-sea": ("r", "ed")}
AMPLITUDE = {"qb-2dof": 0.3, "qb-2dof-vertical": 0.3, "panda-sea": 0.1}


def random_case(rng: np.random.Generator, cases: dict[str, ft.BuiltinCase]):
    name = str(rng.choice(list(METHODS)))
    c = cases[name]
    method = str(rng.choice(METHODS[name]))
    n = c.robot.n
    u = np.linspace(0, 1, 9)
    q0, q1 = c.path(np.array([0.0, 1.0]))
    wp = (q0[None] + u[:, None] * (q1 - q0)[None]
          + AMPLITUDE[name] * rng.normal(size=(9, n)) * np.sin(np.pi * u)[:, None])
    kw = {}
    factors = {}
    for key in ("link_velocity", "link_acceleration", "link_jerk", "link_snap", "motor_angle",
                "motor_velocity", "motor_torque", "elastic_deflection"):
        b = getattr(c.bounds, key)
        if b is None:
            continue
        f = float(np.exp(rng.uniform(np.log(0.3), np.log(3.0))))
        factors[key] = f
        mid, half = 0.5 * (b.lower + b.upper), 0.5 * (b.upper - b.lower)
        kw[key] = ft.Bound(mid - f * half, mid + f * half)
    grid = int(rng.choice([50, 100, 150]))
    return name, method, grid, ft.SplinePath(wp), ft.Bounds(**kw), factors


def one_case(index: int, verbose: bool = False) -> None:
    """Plan case ``index`` of the seeded sequence alone and print what happened."""
    rng = np.random.default_rng(SEED)
    cases = {name: ft.load_case(name) for name in METHODS}
    for _ in range(index + 1):
        name, method, grid, path, bounds, factors = random_case(rng, cases)
    if verbose:
        from flextopp.solvers import banded
        banded.DEFAULT_OPTIONS["verbose"] = True
    c = cases[name]
    print(f"case {index}: {name} {method} N = {grid}, bound factors "
          + ", ".join(f"{k} {v:.3f}" for k, v in factors.items()))
    t0 = time.perf_counter()
    try:
        with threadpool_limits(1):
            p = ft.plan(c.robot, path, bounds, method, options=ft.PlanOptions(grid=grid))
    except ft.InvalidInputError as exc:
        print(f"invalid input: {exc} ({time.perf_counter() - t0:.2f} s)")
        return
    print(f"status {p.status.value}, solver {p.solver}, {p.iterations} iterations, "
          f"{time.perf_counter() - t0:.2f} s, T = {p.duration:.6g}\n{p.message}")
    if p.infeasibility is not None:
        print(f"infeasibility: {p.infeasibility}")


def main(count: int = 300) -> None:
    rng = np.random.default_rng(SEED)
    cases = {name: ft.load_case(name) for name in METHODS}
    outcomes: Counter[str] = Counter()
    solvers: Counter[str] = Counter()
    times: list[float] = []
    peaks: list[float] = []
    ref_err: list[tuple[float, float | None]] = []
    auto_err: list[tuple[float, float, int, float]] = []
    bad_cases: list[str] = []
    fallbacks: list[str] = []
    iters: list[int] = []
    slowest: list[tuple[float, str]] = []
    by_case: dict[tuple[str, str], list[float]] = {}     # plan() times per robot and method
    invalid: Counter[str] = Counter()
    # the contract's price: each case also at the old contract (5e-3), alternating which
    # runs first; (time, iterations, T) per tolerance, for the cases optimal under both
    tight: dict[float, list[tuple[float, int, float]]] = {TOL: [], OLD_TOL: []}
    finest: list[tuple[float, float, int, int]] = []      # 1e-5 vs 1e-3: time and iterations
    r_cases: list[tuple[float, float]] = []               # R: (T - ref) / ref at 1e-3, 5e-3
    old_refused = 0
    singular_ratios: list[float] = []        # smallest |q'| / max of the paths refused
    for k in range(count):
        name, method, grid, path, bounds, _ = random_case(rng, cases)
        c = cases[name]
        old_refused += old_check_refuses(path, grid)
        t0 = time.perf_counter()
        try:
            with threadpool_limits(1):
                p = ft.plan(c.robot, path, bounds, method, options=ft.PlanOptions(grid=grid))
        except ft.InvalidInputError as exc:
            outcomes["invalid input"] += 1
            invalid[f"{type(exc).__name__} on {exc.field}"
                    + (" (singular)" if "singular" in str(exc) else "")] += 1
            if "singular" in str(exc):
                sp = np.linalg.norm(path(np.linspace(0.0, 1.0, 200_001), 1), axis=1)
                singular_ratios.append(float(sp.min() / sp.max()))
            times.append(time.perf_counter() - t0)
            if k < 5:
                print(f"case {k}: invalid input: {exc}")
            continue
        times.append(time.perf_counter() - t0)
        if p.status is ft.Status.OPTIMAL:
            runs = {}
            for tol in ((TOL, OLD_TOL) if k % 2 else (OLD_TOL, TOL)):
                with threadpool_limits(1):
                    t1 = time.perf_counter()
                    q = ft.plan(c.robot, path, bounds, method,
                                options=ft.PlanOptions(grid=grid, dense_tolerance=tol))
                    runs[tol] = (time.perf_counter() - t1, q.iterations, q.duration, q.status)
            if all(r[3] is ft.Status.OPTIMAL for r in runs.values()):
                for tol, r in runs.items():
                    tight[tol].append(r[:3])
                if method == "r":
                    ref = toppra_reference(c, path, bounds)
                    if ref is not None:
                        r_cases.append(((runs[TOL][2] - ref) / ref,
                                        (runs[OLD_TOL][2] - ref) / ref))
            if k % FINEST_EVERY == 0:
                with threadpool_limits(1):
                    t1 = time.perf_counter()
                    f = ft.plan(c.robot, path, bounds, method,
                                options=ft.PlanOptions(grid=grid, dense_tolerance=1e-5))
                    tf = time.perf_counter() - t1
                if f.status is ft.Status.OPTIMAL and runs[TOL][3] is ft.Status.OPTIMAL:
                    finest.append((tf, runs[TOL][0], f.iterations, runs[TOL][1]))
        by_case.setdefault((name, method), []).append(times[-1])
        outcomes[p.status.value] += 1
        solvers[str(getattr(p, "solver", "ipopt"))] += 1
        label = f"case {k}: {name} {method} N = {grid}"
        slowest.append((times[-1], f"{label}: {p.status.value}, {p.solver}, "
                        f"{p.iterations} iterations"))
        if p.solver != "none":
            iters.append(p.iterations)
        if p.solver == "ipopt":
            fallbacks.append(f"{label}: {p.status.value} ({p.message[-100:]})")
        if p.status is ft.Status.OPTIMAL and p.verification is not None:
            peaks.append(p.verification.worst_constrained[1])
            if len(peaks) % REF_EVERY == 1:
                with threadpool_limits(1):
                    ref = ft.plan(c.robot, path, bounds, method,
                                  options=ft.PlanOptions(grid=8 * grid, accuracy=False))
                if ref.status is ft.Status.OPTIMAL:
                    ref_err.append(((p.duration - ref.duration) / ref.duration,
                                    None if p.duration_error is None
                                    else p.duration_error / p.duration))
                # grid="auto" against a reference twice as fine as the grid it ends on
                with threadpool_limits(1):
                    t1 = time.perf_counter()
                    try:
                        pa = ft.plan(c.robot, path, bounds, method,
                                     options=ft.PlanOptions(grid="auto"))
                    except ft.InvalidInputError:
                        # the path checks sample the path on auto's first grid (N = 50):
                        # a near-singular point can be found there and not on N
                        pa = None
                    t_auto = time.perf_counter() - t1
                    if (pa is not None and pa.status is ft.Status.OPTIMAL
                            and pa.duration_error is not None):
                        r2 = ft.plan(c.robot, path, bounds, method,
                                     options=ft.PlanOptions(grid=min(2 * pa.grid, 6400),
                                                            accuracy=False))
                        if r2.status is ft.Status.OPTIMAL:
                            auto_err.append(((pa.duration - r2.duration) / r2.duration,
                                             pa.duration_error / pa.duration, pa.grid,
                                             t_auto))
        elif p.status not in (ft.Status.INFEASIBLE,):
            bad_cases.append(f"{label}: {p.status.value} ({p.message[:80]})")
        print(f"{k:4d} {name:17s} {method:6s} N={grid:3d} {outcomes.most_common(1)} "
              f"{times[-1]:.2f} s", flush=True)
    q = statistics.quantiles(times, n=10, method="inclusive")
    lines = ["# Randomized robustness benchmark", "",
             f"`python bench/bench_robustness.py {count}` (seed {SEED}): random C^4 paths on the "
             "three built-in robots, every method, N in {50, 100, 150}, each bound's "
             "half-width scaled by a random factor in [0.3, 3]; BLAS threads pinned to 1.", "",
             "| outcome | cases |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(outcomes.items())]
    lines += ["", "| invalid input | cases |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(invalid.items())]
    lines += ["", f"The singularity check before this one (the tangent turning by more than 90 "
              f"degrees between two of 8 N samples) refused {old_refused} of these paths; "
              f"this one {len(singular_ratios)}, whose smallest |q'| on 200,001 points is "
              + (", ".join(f"{r:.1e}" for r in sorted(singular_ratios)) or "-")
              + " of its largest (a regular path: >= 1e-3)."]
    lines += ["", "| solver of the returned plan | cases |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(solvers.items())]
    ran = sum(v for k, v in solvers.items() if k != "none")
    if ran:
        lines += ["", f"Plans returned by the banded solver without IPOPT: {solvers['banded']} "
                  f"of {ran} that ran a solver ({100.0 * solvers['banded'] / ran:.1f} %, "
                  "target >= 99 %)."]
        lines += [f"- IPOPT: {b}" for b in fallbacks[:20]]
    lines += ["", f"Cases ending neither optimal, infeasible nor rejected: {len(bad_cases)} "
              "(target 0)."]
    lines += [f"- {b}" for b in bad_cases[:20]]
    if peaks:
        pk = np.array(peaks)
        lines += ["", f"Worst dense peak of an optimal plan: {pk.max():.5f} (contract <= 1 + "
                  f"{TOL:g}); above 1.0005: {int(np.sum(pk > 1.0005))} of {pk.size}."]
    if tight[TOL]:
        a, b = np.array(tight[TOL]), np.array(tight[OLD_TOL])
        lines += ["", f"## The contract's price ({len(a)} cases optimal under both)", "",
                  f"Each optimal case planned again at dense_tolerance {TOL:g} and {OLD_TOL:g} "
                  "(the contract before), alternating which runs first, BLAS threads pinned "
                  "to 1.", "",
                  "| | 1e-3 / 5e-3 |", "|---|---|",
                  f"| plan() time, median of the per-case ratios | "
                  f"{np.median(a[:, 0] / b[:, 0]):.2f} |",
                  f"| plan() time, p90 of the ratios | "
                  f"{np.percentile(a[:, 0] / b[:, 0], 90):.2f} |",
                  f"| plan() time, total | {a[:, 0].sum() / b[:, 0].sum():.2f} |",
                  f"| iterations, total | {a[:, 1].sum() / b[:, 1].sum():.2f} |",
                  f"| T, median relative change | {np.median(a[:, 2] / b[:, 2] - 1):+.2e} |",
                  f"| T, largest relative change | {np.max(a[:, 2] / b[:, 2] - 1):+.2e} |"]
    if finest:
        f = np.array(finest)
        lines += ["", f"At dense_tolerance 1e-5 (every {FINEST_EVERY}th case, {len(f)} optimal "
                  f"under both): plan() time {f[:, 0].sum() / f[:, 1].sum():.2f}x, "
                  f"iterations {f[:, 2].sum() / f[:, 3].sum():.2f}x those at 1e-3 (totals)."]
    if r_cases:
        e = np.array(r_cases)
        lines += ["", f"## T of R against the converged optimum ({len(e)} optimal R cases)", "",
                  "Reference: toppra on the same path at 4000 and 8000 intervals, "
                  "Richardson-extrapolated (toppra converges at first order; its residual "
                  "~1e-5). flextopp at the case's N (50-150) lies above the optimum by its "
                  "discretisation error; below it only by what a peak above the bound buys.", "",
                  "| dense_tolerance | median (T - ref) / ref | min | cases below ref by > 1e-4 |",
                  "|---|---|---|---|"]
        for col, tol in ((0, TOL), (1, OLD_TOL)):
            lines.append(f"| {tol:g} | {np.median(e[:, col]):+.2e} | {e[:, col].min():+.2e} | "
                         f"{int(np.sum(e[:, col] < -1e-4))} |")
    if ref_err:
        errs = np.array([e for e, _ in ref_err])
        est = [(e, d) for e, d in ref_err if d is not None]
        lines += ["", f"T against a grid 8x finer on {len(ref_err)} optimal cases: median "
                  f"{np.median(errs):+.2e}, max |.| {np.max(np.abs(errs)):.2e} relative."]
        if est:
            ratio = np.array([d / e for e, d in est if e > 0])
            if ratio.size:
                lines += [f"duration_error / true error: median {np.median(ratio):.2f}, "
                          f"min {ratio.min():.2f}, max {ratio.max():.2f} ({ratio.size} cases)."]
    if auto_err:
        ae = np.array([a for a, _, _, _ in auto_err])
        est = np.array([d for _, d, _, _ in auto_err])
        Ns = [n for _, _, n, _ in auto_err]
        lines += ["", f"`grid=\"auto\"` (tolerance 0.1 %) on the same {len(auto_err)} cases, "
                  "against a grid twice as fine as the one it ends on: T median "
                  f"{np.median(ae):+.2e}, max |.| {np.max(np.abs(ae)):.2e} relative (its "
                  f"estimate: median {np.median(est):.2e}, max {est.max():.2e}); final N "
                  f"{min(Ns)}-{max(Ns)} (median {int(np.median(Ns))}); plan() median "
                  f"{statistics.median([t for *_, t in auto_err]):.2f} s."]
    lines += ["", f"plan() wall time: median {statistics.median(times):.3f} s, p90 {q[-1]:.3f} s, "
              f"max {max(times):.3f} s."]
    if iters:
        lines += [f"Iterations of the local solves (all phases, refinements, second grid): "
                  f"median {statistics.median(iters):.0f}, max {max(iters)}."]
    lines += ["", "plan() per robot and method (the cases that were not rejected), against the "
              "built-in case of that robot and method in this run (N = 150, default options "
              "as in the cases; median of 5 after a warm-up); target: p90 <= 3x the built-in "
              "case's time.", "",
              "| robot | method | cases | median [s] | p90 [s] | built-in case [s] | "
              "p90 / built-in |", "|---|---|---|---|---|---|---|"]
    for (name, method), ts in sorted(by_case.items()):
        c = cases[name]
        ref_t = []
        with threadpool_limits(1):
            for _ in range(6):
                t1 = time.perf_counter()
                ft.plan(c.robot, c.path, c.bounds, method)
                ref_t.append(time.perf_counter() - t1)
        ref = statistics.median(ref_t[1:])
        p90 = float(np.percentile(ts, 90))
        lines.append(f"| {name} | {method} | {len(ts)} | {statistics.median(ts):.3f} | "
                     f"{p90:.3f} | {ref:.3f} | {p90 / ref:.1f} |")
    lines += ["", "Slowest cases:"]
    lines += [f"- {t:.2f} s, {what}" for t, what in sorted(slowest, reverse=True)[:5]]
    lines += regularity_campaign(cases)
    write_section("robustness", lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", nargs="?", type=int, default=300)
    ap.add_argument("--case", type=int, default=None, help="plan only this case")
    ap.add_argument("--verbose", action="store_true", help="banded solver iteration log")
    args = ap.parse_args()
    if args.case is not None:
        one_case(args.case, args.verbose)
    else:
        main(args.cases)
