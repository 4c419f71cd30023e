"""Antagonistic variable-stiffness actuators on qbmove-2dof (two motors per joint, the
qbmove's sinh springs): plan() time against qb-2dof's linear ED side by side (alternating,
medians, BLAS threads pinned to one), IPOPT against the banded solver on the same NLP, and
the issue's study: (a) the linear model's plan executed on the pair, (b) the pair's plan at
the default presets, (c) the best constant preset by a `flextopp batch` sweep, (d) the
preset planned with the motion (``PlanOptions(preset="planned")``), from the default
presets and from (c)'s.  Writes
docs/bench/vsa.md and docs/figures/vsa.png.

    python bench/bench_vsa.py [REPEAT]      (default 7)
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

import flextopp as ft
from flextopp.model.pairs import AntagonisticPair
from flextopp.model.springs import QBMOVE_A, QBMOVE_K, SinhSpring
from common import DOCS, executed_error_panel, write_section

PRESETS = [round(float(p), 3) for p in np.arange(0.20, 0.751, 0.05)]


def _bounds_table(b: ft.Bounds) -> dict:
    """The qbmove-2dof case's bounds as a case-file table (symmetric, one per joint)."""
    out = {}
    for name in ("link_velocity", "link_acceleration", "motor_angle", "motor_velocity",
                 "motor_torque", "elastic_deflection"):
        bound = getattr(b, name)
        out[name] = [float(x) for x in bound.upper]
    return out


def main(repeat: int = 7) -> None:
    vsa = ft.load_case("qbmove-2dof")
    lin = ft.load_case("qb-2dof")
    common = vsa.robot.with_springs([SinhSpring.antagonistic(QBMOVE_K, QBMOVE_A, s.preset)
                                     for s in vsa.robot.springs])
    # the common mode (one motor of inertia B through the pair's link law) with the
    # motors' deflection bound moved onto it: 0.8 - p (no torque per motor)
    p = np.array([s.preset for s in vsa.robot.springs])
    common_bounds = ft.Bounds(**{**{k: getattr(vsa.bounds, k) for k in
                                    ("link_velocity", "link_acceleration", "link_jerk",
                                     "link_snap", "motor_angle", "motor_velocity",
                                     "motor_torque")},
                                 "elastic_deflection": ft.Bound.symmetric(0.8 - p)})
    runs = {"qb-2dof, linear springs (one motor per joint)": (lin.robot, lin.path, lin.bounds),
            "qb-2dof, the pair's common mode (one sinh spring and motor)":
                (common, vsa.path, common_bounds),
            "qbmove-2dof, two motors per joint": (vsa.robot, vsa.path, vsa.bounds)}
    lines = ["# Antagonistic variable-stiffness actuators (qbmove-2dof)", "",
             f"`python bench/bench_vsa.py {repeat}`: ED, N = 150, the default accuracy "
             f"estimate; plan() medians of {repeat} alternating runs, BLAS on one thread.",
             ""]
    with threadpool_limits(1):
        plans = {k: ft.plan(*v, "ed") for k, v in runs.items()}
        times: dict[str, list[float]] = {k: [] for k in runs}
        for _ in range(repeat):
            for k, v in runs.items():
                t = time.perf_counter()
                ft.plan(*v, "ed")
                times[k].append(time.perf_counter() - t)
        med = {k: statistics.median(v) for k, v in times.items()}
        base = med["qb-2dof, linear springs (one motor per joint)"]
        lines += ["| robot | T [s] | banded iterations | plan() [ms] | ratio to qb-2dof | "
                  "IPOPT's T - banded's |", "|---|---|---|---|---|---|"]
        for k, v in runs.items():
            pl = plans[k]
            ip = ft.plan(*v, "ed", options=ft.PlanOptions(solver="ipopt"))
            lines.append(f"| {k} | {pl.duration:.6f} | {pl.iterations} | {med[k] * 1e3:.1f} "
                         f"| {med[k] / base:.2f} | {ip.duration - pl.duration:+.1e} |")
    lines += ["", "The issue's target for a fixed preset: within 2x of qb-2dof's ED plan()."]

    # (a) and (b): executed on the pair (simulated)
    own = plans["qbmove-2dof, two motors per joint"]
    linear = ft.plan(lin.robot, vsa.path, vsa.bounds, "ed")
    on_pair = ft.simulate(linear, ft.SimulationOptions(springs=vsa.robot.springs))
    on_own = ft.simulate(own)
    # (c): a constant preset swept through flextopp batch (both joints the same preset)
    base_case = {"robot": {"builtin": "qb-2dof",
                           "spring": {"law": "vsa", "k": QBMOVE_K, "a": QBMOVE_A,
                                      "preset": 0.6}},
                 "bounds": _bounds_table(vsa.bounds), "plan": {"method": "ed"}}
    df = ft.plan_many(ft.Sweep(base=base_case, axes={"robot.spring.preset": PRESETS}),
                      workers=0, progress=False)
    ok = df[df["status"] == "optimal"]
    best = ok.loc[ok["T"].idxmin()]
    lines += ["", "## The study: T and motor peaks on qbmove-2dof", "",
              "Simulated as docs/bench/springs.md (motors position-controlled at 30 Hz "
              "bandwidth with torque feed-forward); the linear model's motor references run "
              "on the pair as its equilibrium position with each motor at +- p, each motor's "
              "feed-forward B theta'' + phi(theta - q +- p) along the planned motion.", "",
              "| plan | T [s] | executed: link tracking error [rad] | settled 0.3 s after T | "
              "motor velocity peak | motor torque peak |", "|---|---|---|---|---|---|"]
    for name, pl, r in (("(a) made for linear springs (qb-2dof's K at rest)", linear,
                         on_pair),
                        ("(b) made for the pair, default presets (0.598, 0.537 rad)", own,
                         on_own)):
        lines.append(f"| {name} | {pl.duration:.4f} | {r.tracking_error:.2e} | "
                     f"{'yes' if r.settled else 'no'} | {r.peaks['motor_velocity']:.3f} | "
                     f"{r.peaks['motor_torque']:.3f} |")
    lines.append(f"| (c) the best constant preset of the sweep, p = "
                 f"{best['robot.spring.preset']:.2f} rad (both joints) | {best['T']:.4f} | "
                 f"| | {best['peak_motor_velocity']:.3f} (dense) | "
                 f"{best['peak_motor_torque']:.3f} (dense) |")
    # (d): the preset planned with the motion, from the default presets and from (c)'s
    planned = {}
    at_c = vsa.robot.with_springs([AntagonisticPair.qbmove(float(best["robot.spring.preset"]))
                                   for _ in vsa.robot.springs])
    for name, robot in (("the default presets", vsa.robot), ("(c)'s preset", at_c)):
        t = time.perf_counter()
        pl = ft.plan(robot, vsa.path, vsa.bounds, "ed",
                     options=ft.PlanOptions(preset="planned"))
        planned[name] = (pl, time.perf_counter() - t, ft.simulate(pl))
    for name, (pl, secs, r) in planned.items():
        rng = ", ".join(f"{min(s.schedule.p):.3f}-{max(s.schedule.p):.3f}"
                        if s.schedule is not None else f"{s.preset:.3f}"
                        for s in pl.robot.springs)
        lines.append(f"| (d) the preset planned with the motion, from {name} (p(s) per joint: "
                     f"{rng} rad; plan() {secs:.1f} s) | {pl.duration:.4f} | "
                     f"{r.tracking_error:.2e} | {'yes' if r.settled else 'no'} | "
                     f"{r.peaks['motor_velocity']:.3f} | {r.peaks['motor_torque']:.3f} |")
    d_best = min(pl.duration for pl, _, _ in planned.values())
    lines += ["", f"The planned preset is {100 * (1 - d_best / best['T']):.1f} % faster than "
              f"the best constant preset of the sweep (c) and "
              f"{100 * (1 - d_best / own.duration):.1f} % faster than the default presets (b): "
              "the two joints take different presets (the sweep gives both the same), "
              "and each changes along the path. From (c)'s preset it is never slower than "
              "(c) (that preset is one of its starts, a feasible point). The issue's target "
              "for a planned preset, within 4x of qb-2dof's ED plan(), is not met: the "
              "planned preset is IPOPT's (seconds), not the banded solver's."]
    lines += ["", "## T over a constant preset p (`flextopp batch`, "
              "\"robot.spring.preset\" swept)", "",
              "| p [rad] | K at rest [N m/rad] | status | T [s] | motor torque peak | "
              "deflection peak |", "|---|---|---|---|---|---|"]
    for _, row in df.iterrows():
        pp = float(row["robot.spring.preset"])
        k0 = 2 * QBMOVE_K * QBMOVE_A * np.cosh(QBMOVE_A * pp)
        T = f"{row['T']:.4f}" if row["status"] == "optimal" else "-"
        lines.append(f"| {pp:.2f} | {k0:.3f} | {row['status']} | {T} | "
                     f"{row['peak_motor_torque']:.3f} | {row['peak_elastic_deflection']:.3f} |")
    write_section("vsa", lines)
    _figure(linear, own, on_pair, on_own, df, planned)


def _figure(linear, own, on_pair, on_own, df, planned) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 4, figsize=(20, 3.6))
    executed_error_panel(ax[0], ((on_pair, linear, "(a) plan for linear springs", "-"),
                                 (on_own, own, "(b) plan for the pair", "--")),
                         "executed on qbmove-2dof (two motors per joint)", fontsize=8)
    tr = own.sample(1000.0)
    for c, (nm, st) in enumerate(zip(own.robot.motor_names, ("-", "-.", "-", "-."))):
        ax[1].plot(tr.t, tr.signals["motor_torque"][:, c], st, label=nm,
                   color=f"C{c // 2}")
    ax[1].axhline(3.0, color="gray", ls=":")
    ax[1].axhline(-3.0, color="gray", ls=":")
    ax[1].set_xlabel("t [s]")
    ax[1].set_ylabel("motor torque [N m]")
    ax[1].set_title("(b): each motor's torque, bound dotted")
    ax[1].legend(fontsize=8, ncol=2)
    ok = df["status"] == "optimal"
    ax[2].plot(df["robot.spring.preset"][ok], df["T"][ok], "o-", label="(c) constant preset")
    ax[2].axhline(own.duration, color="C1", ls="--", label="(b) default presets")
    d = min((v[0] for v in planned.values()), key=lambda pl: pl.duration)
    ax[2].axhline(d.duration, color="C2", ls="-.", label="(d) planned preset")
    ax[2].set_xlabel("preset p [rad] (both joints)")
    ax[2].set_ylabel("T [s]")
    ax[2].set_title("T over the preset")
    ax[2].legend(fontsize=8)
    trd = d.sample(1000.0)
    for j, nm in enumerate(d.robot.joint_names):
        ax[3].plot(trd.s, trd.signals["preset"][:, j], color=f"C{j}", label=f"{nm} (d)")
        ax[3].axhline(own.robot.springs[j].preset, color=f"C{j}", ls=":", lw=0.9,
                      label=f"{nm} default")
    ax[3].set_xlabel("path coordinate s")
    ax[3].set_ylabel("preset p [rad]")
    ax[3].set_title(f"(d): the preset planned with the motion, T = {d.duration:.3f} s")
    ax[3].legend(fontsize=8, ncol=2)
    fig.tight_layout()
    out = DOCS / "figures"
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "vsa.png", dpi=110)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 7)
