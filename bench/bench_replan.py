"""Re-planning latency side by side in one run (alternating, BLAS pinned to one thread):
``ft.replan`` from states sampled along each reference plan, seeded (the remainder of the
plan's own NLP, warm from its final iterate) against the same plan without its seed (a
fresh transcription of the rest of the path, cold; the way every re-plan went before), and
the simulated loop at 20 Hz on qb-2dof ED, exact and with a 5 % stiffness error.  Writes
docs/bench/replan.md.

    python bench/bench_replan.py [STATES]        (default 20)
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

import flextopp as ft
from common import write_section

CASES = (("qb-2dof", "ed"), ("qb-2dof", "ic"), ("qb-2dof", "r"), ("qb-2dof-vertical", "ed"),
         ("panda-sea", "ed"))


def _p(xs: list[float], q: float) -> float:
    return float(np.quantile(np.asarray(xs), q))


def main(states: int = 20) -> None:
    lines = ["# Re-planning", "",
             "`ft.replan(plan, plan.state_at(t))` at %d times spread over each plan "
             "(2 %%-90 %% of T), seeded and without the seed (`replace(plan, seed=None)`: a "
             "fresh transcription of the rest, the way before), alternating, BLAS pinned to "
             "one thread, after one warm-up re-plan each. Latency in ms; iterations of "
             "every solve of the re-plan; Bellman: max |t + T_rest - T| / T." % states, "",
             "| case | seeded: median, p99 [ms] | without: median, p99 [ms] | ratio of "
             "medians | iterations seeded / without (median) | Bellman seeded / without | "
             "seeded re-plans on the plan's points |",
             "|---|---|---|---|---|---|---|"]
    with threadpool_limits(1):
        for name, m in CASES:
            c = ft.load_case(name)
            p = ft.plan(c.robot, c.path, c.bounds, m)
            bare = replace(p, seed=None)
            ts = np.linspace(0.02, 0.9, states) * p.duration
            for q in (p, bare):
                ft.replan(q, q.state_at(float(ts[0])))
            lat: dict[str, list[float]] = {"s": [], "b": []}
            its: dict[str, list[int]] = {"s": [], "b": []}
            bell: dict[str, list[float]] = {"s": [], "b": []}
            on_points = 0
            for t in ts:
                for key, q in (("s", p), ("b", bare)):
                    st = q.state_at(float(t))
                    t0 = time.perf_counter()
                    r = ft.replan(q, st)
                    lat[key].append(time.perf_counter() - t0)
                    its[key].append(r.iterations)
                    if r.status is ft.Status.OPTIMAL:
                        bell[key].append(abs(t + r.duration - p.duration) / p.duration)
                    if key == "s":
                        on_points += "(warm start)" in r.message and "remainder" in r.message
            ms = {k: (1e3 * statistics.median(v), 1e3 * _p(v, 0.99)) for k, v in lat.items()}
            lines.append(
                f"| {name} {m.upper()} | {ms['s'][0]:.1f}, {ms['s'][1]:.1f} | "
                f"{ms['b'][0]:.1f}, {ms['b'][1]:.1f} | {ms['s'][0] / ms['b'][0]:.2f} | "
                f"{statistics.median(its['s']):.0f} / {statistics.median(its['b']):.0f} | "
                f"{max(bell['s'], default=float('nan')):.1e} / "
                f"{max(bell['b'], default=float('nan')):.1e} | {on_points} of {states} |")
        lines += ["", "## In the simulated loop (qb-2dof ED, re-planning at 20 Hz)", "",
                  "Peaks are executed |x| / bound (the dense contract: 1.001); margin: the "
                  "fraction of the motor torque and velocity bounds each re-plan keeps free "
                  "for the PD loop; hand-over: how a re-plan's references take over.", "",
                  "| plant | re-planned | motor torque peak | motor velocity peak | tracking "
                  "[rad] | settled | planned T [s] | re-plans (failed) | latency median, "
                  "p99 [ms] |",
                  "|---|---|---|---|---|---|---|---|---|"]
        c = ft.load_case("qb-2dof")
        p = ft.plan(c.robot, c.path, c.bounds, "ed")
        loops = [(None, 0.0, "bumpless"), (20.0, 0.0, "at_once"), (20.0, 0.0, "bumpless"),
                 (20.0, 0.03, "at_once"), (20.0, 0.03, "bumpless")]
        for err in (0.0, 0.05):
            for rate, margin, handover in loops:
                r = ft.simulate(p, ft.SimulationOptions(stiffness_error=err, replan_rate=rate,
                                                        replan_margin=margin,
                                                        replan_handover=handover))
                lat_s = list(r.replan_seconds)
                lt = (f"{1e3 * statistics.median(lat_s):.1f}, {1e3 * _p(lat_s, 0.99):.1f}"
                      if lat_s else "-")
                how = (f"20 Hz, margin {100 * margin:g} %, {handover}" if rate else
                       "open loop")
                lines.append(
                    f"| stiffness {100 * err:+.0f} % | {how} | "
                    f"{r.peaks['motor_torque']:.4f} | {r.peaks['motor_velocity']:.4f} | "
                    f"{r.tracking_error:.2e} | {r.settled} | {r.planned_duration:.4f} | "
                    f"{len(lat_s)} ({r.replan_failures}) | {lt} |")
    write_section("replan", lines)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
