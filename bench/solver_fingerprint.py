"""The solver's fingerprint, for a change that must not change what it computes (a rewrite
of the banded solver's code): per case the status, T (every digit), the iterations and the
solver, on the five reference cases, qbmove-2dof ED and the 300 randomized cases of
bench_robustness.py (the same seeded sequence), each a whole default plan() (refinement
and accuracy estimate included).

    python bench/solver_fingerprint.py OUT.json            record
    python bench/solver_fingerprint.py OUT.json BASE.json  record, then compare with BASE:
        exit 1 when a status, solver or iteration count differs, or T by more than 1e-9
        relative
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

import flextopp as ft
from bench_robustness import METHODS, SEED, random_case

#: the five reference cases (docs/reference-robots.md) and the VSA arm
REFERENCE = (("qb-2dof", "r"), ("qb-2dof", "ic"), ("qb-2dof", "ed"),
             ("qb-2dof-vertical", "ed"), ("panda-sea", "ed"), ("qbmove-2dof", "ed"))

#: T may differ by round-off only (the same operations, regrouped)
T_REL = 1e-9


def record(count: int = 300) -> dict[str, dict]:
    out: dict[str, dict] = {}

    def one(key: str, fn) -> None:
        t0 = time.perf_counter()
        try:
            with threadpool_limits(1):
                p = fn()
        except ft.InvalidInputError as exc:
            out[key] = {"status": f"invalid: {exc.field}"}
            return
        out[key] = {"status": p.status.value, "T": p.duration, "iterations": p.iterations,
                    "solver": p.solver, "error": p.duration_error,
                    "seconds": time.perf_counter() - t0}

    for name, method in REFERENCE:
        c = ft.load_case(name)
        one(f"{name} {method}", lambda: ft.plan(c.robot, c.path, c.bounds, method))
    rng = np.random.default_rng(SEED)
    cases = {name: ft.load_case(name) for name in METHODS}
    for k in range(count):
        name, method, grid, path, bounds, _ = random_case(rng, cases)
        c = cases[name]
        one(f"random {k}", lambda: ft.plan(c.robot, path, bounds, method,
                                           options=ft.PlanOptions(grid=grid)))
    return out


def compare(new: dict[str, dict], base: dict[str, dict]) -> list[str]:
    bad = []
    for key, b in base.items():
        n = new.get(key)
        if n is None:
            bad.append(f"{key}: missing")
            continue
        for f in ("status", "solver", "iterations"):
            if n.get(f) != b.get(f):
                bad.append(f"{key}: {f} {b.get(f)} -> {n.get(f)}")
        tb, tn = b.get("T"), n.get("T")
        if tb is not None and tn is not None and np.isfinite(tb) and \
                abs(tn - tb) > T_REL * abs(tb):
            bad.append(f"{key}: T {tb!r} -> {tn!r}")
    return bad


def main() -> int:
    out = record()
    with open(sys.argv[1], "w") as fh:
        json.dump(out, fh, indent=0)
    if len(sys.argv) > 2:
        with open(sys.argv[2]) as fh:
            base = json.load(fh)
        bad = compare(out, base)
        t_new = sorted(v.get("seconds", 0.0) for v in out.values())
        t_old = sorted(v.get("seconds", 0.0) for v in base.values())
        print(f"{len(base)} cases, {len(bad)} differ; plan() median {np.median(t_new):.4f} s "
              f"(base {np.median(t_old):.4f} s), p90 {np.quantile(t_new, 0.9):.4f} s "
              f"(base {np.quantile(t_old, 0.9):.4f} s)")
        for line in bad:
            print(" ", line)
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
