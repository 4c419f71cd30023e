"""The banded interior-point solver against IPOPT on the same NLP, side by side in one run.

For each case: the first NLP that ``plan()`` solves (constant-speed start), solved
alternately by IPOPT (CasADi, the NLP built once and cached) and by the banded solver,
``REPEAT`` times each; medians of the solve times.  Setup is the one-off cost of a new
structure: CasADi's NLP build for IPOPT, the B-spline maps for the banded solver.  BLAS is
pinned to one thread for the whole run (threadpoolctl), as the banded solver does anyway.
Writes docs/bench/banded.md.
"""

from __future__ import annotations

import statistics
import sys
import time

from threadpoolctl import threadpool_limits

from flextopp.solvers import banded_nlp
from flextopp.solvers.banded import BandedSolver
from flextopp.solvers.ipopt import solver_for
from common import first_nlp, write_section

CASES = [("qb-2dof", "r", 150), ("qb-2dof", "ic", 150), ("qb-2dof", "ed", 150),
         ("qb-2dof-vertical", "ed", 150), ("panda-sea", "ed", 150), ("qb-2dof", "ed", 1500)]
REPEAT = 5


def one_case(name: str, method: str, N: int, repeat: int = REPEAT) -> dict:
    nlp = first_nlp(name, method, N)
    grid, u, canon, z0 = nlp.grid, nlp.u, nlp.canon, nlp.constant_guess()
    t = time.perf_counter()
    ip = solver_for(grid, u, canon)
    ip_setup = time.perf_counter() - t
    banded_nlp.STRUCTURE_CACHE.clear()      # time the banded solver's structure too
    t = time.perf_counter()
    bd = BandedSolver(grid, u)
    bd_setup = time.perf_counter() - t
    ti, tb, si, sb = [], [], None, None
    for _ in range(repeat):                 # alternating, so both see the same load
        si = ip.solve(canon, z0)
        ti.append(si.seconds)
        sb = bd.solve(canon, z0)
        tb.append(sb.seconds)
    assert si is not None and sb is not None
    return {"case": name, "method": method.upper(), "N": N, "ipopt_s": statistics.median(ti),
            "banded_s": statistics.median(tb), "ipopt_it": si.iterations,
            "banded_it": sb.iterations, "ipopt_setup": ip_setup, "banded_setup": bd_setup,
            "T_ipopt": si.objective, "T_banded": sb.objective,
            "status": f"{si.outcome.value} / {sb.outcome.value}"}


def main(cases: list[tuple[str, str, int]] = CASES) -> None:
    rows = []
    with threadpool_limits(1):
        warm = first_nlp("qb-2dof", "ed", 20)     # loads (or compiles) the numba kernels
        BandedSolver(warm.grid, warm.u).solve(warm.canon, warm.constant_guess())
        for name, method, N in cases:
            rows.append(one_case(name, method, N))
            print(rows[-1], file=sys.stderr, flush=True)
    lines = ["# Banded interior-point solver vs IPOPT", "",
             "Same NLP (first NLP of `plan()`, constant-speed start), solved alternately "
             f"{REPEAT} times by each solver in one run of `bench/bench_banded.py` on this "
             "2-core machine, BLAS pinned to one thread; times are medians of the solve "
             "alone. Setup: CasADi's NLP build (IPOPT) or the B-spline maps (banded), paid "
             "once per grid and set of evaluation points.", "",
             "| case | method | N | IPOPT [s] | banded [s] | speed-up | IPOPT it. | banded it. "
             "| IPOPT setup [s] | banded setup [s] | T IPOPT [s] | (T banded - T IPOPT) / T "
             "| status (IPOPT / banded) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['method']} | {r['N']} | {r['ipopt_s']:.4f} | "
            f"{r['banded_s']:.4f} | {r['ipopt_s'] / r['banded_s']:.1f}x | {r['ipopt_it']} | "
            f"{r['banded_it']} | {r['ipopt_setup']:.3f} | {r['banded_setup']:.4f} | "
            f"{r['T_ipopt']:.9f} | {(r['T_banded'] - r['T_ipopt']) / r['T_ipopt']:+.1e} | "
            f"{r['status']} |")
    small = {(r["case"], r["method"]): r for r in rows if r["N"] == 150}
    big = [r for r in rows if r["N"] == 1500]
    if big and ("qb-2dof", "ED") in small:
        b, s = big[0], small["qb-2dof", "ED"]
        lines += ["", f"Growth of a qb-2dof ED solve from N = 150 to N = 1500: banded "
                  f"{b['banded_s'] / s['banded_s']:.1f}x in time and "
                  f"{b['banded_it'] / s['banded_it']:.2f}x in iterations; IPOPT "
                  f"{b['ipopt_s'] / s['ipopt_s']:.1f}x and "
                  f"{b['ipopt_it'] / s['ipopt_it']:.2f}x."]
    write_section("banded", lines)


if __name__ == "__main__":
    main()
