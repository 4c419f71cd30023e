"""Nonlinear springs: plan() time against the linear model side by side (alternating,
medians, BLAS threads pinned to one), the banded solver against IPOPT on the same NLP, the
paper's Table II experiment on the nonlinear actuator, and T over the qbmove's constant
stiffness preset.  Writes docs/bench/springs.md and docs/figures/springs.png.

    python bench/bench_springs.py [REPEAT]      (default 7)
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import flextopp as ft
from flextopp.model.springs import PolynomialSpring, SinhSpring, TabulatedSpring
from common import DOCS, executed_error_panel, write_section

#: the qbmove's springs (docs/reference-robots.md)
QB_K, QB_A = 0.0019, 8.9992


def presets(K: np.ndarray) -> list[float]:
    return [float(np.arccosh(k / (2 * QB_K * QB_A)) / QB_A) for k in K]


def robots(case: ft.BuiltinCase) -> dict[str, ft.Robot]:
    r = case.robot
    K = r.stiffness
    x = np.linspace(-0.6, 0.6, 25)
    return {
        "linear (qb-2dof)": r,
        "qbmove sinh, paper's K at rest": r.with_springs(
            [SinhSpring.antagonistic(QB_K, QB_A, p) for p in presets(K)]),
        "cubic hardening K x + 10 K x^3": r.with_springs(
            [PolynomialSpring((k, 0.0, 10 * k)) for k in K]),
        "table of the sinh law, 25 points": r.with_springs(
            [TabulatedSpring(tuple(x), tuple(SinhSpring.antagonistic(QB_K, QB_A, p).psi(x)))
             for p in presets(K)]),
    }


def main(repeat: int = 7) -> None:
    case = ft.load_case("qb-2dof")
    rs = robots(case)
    lines = ["# Nonlinear springs", "",
             f"`python bench/bench_springs.py {repeat}`: qb-2dof's path and bounds, ED, "
             "N = 150, the default accuracy estimate; medians of "
             f"{repeat} alternating runs, BLAS on one thread.", ""]
    with threadpool_limits(1):
        plans = {k: ft.plan(r, case.path, case.bounds, "ed") for k, r in rs.items()}
        times: dict[str, list[float]] = {k: [] for k in rs}
        for _ in range(repeat):
            for k, r in rs.items():
                t = time.perf_counter()
                ft.plan(r, case.path, case.bounds, "ed")
                times[k].append(time.perf_counter() - t)
        med = {k: statistics.median(v) for k, v in times.items()}
        base = med["linear (qb-2dof)"]
        lines += ["| springs | T [s] | banded iterations | plan() [ms] | ratio to linear | "
                  "IPOPT's T - banded's |", "|---|---|---|---|---|---|"]
        for k, r in rs.items():
            p = plans[k]
            ip = ft.plan(r, case.path, case.bounds, "ed",
                         options=ft.PlanOptions(solver="ipopt"))
            lines.append(f"| {k} | {p.duration:.6f} | {p.iterations} | {med[k] * 1e3:.1f} | "
                         f"{med[k] / base:.2f} | {ip.duration - p.duration:+.1e} |")
    # the paper's Table II experiment on the nonlinear actuator
    qb = rs["qbmove sinh, paper's K at rest"]
    lin, own = plans["linear (qb-2dof)"], plans["qbmove sinh, paper's K at rest"]
    on_nl = ft.simulate(lin, ft.SimulationOptions(springs=qb.springs))
    on_own = ft.simulate(own)
    lines += ["", "## Executed on the qbmove springs (simulated, motors position-controlled "
              "at 30 Hz bandwidth, torque feed-forward)", "",
              "| plan | planned T [s] | link tracking error [rad] | settled within 1e-3 rad "
              "0.3 s after T | motor velocity peak | motor torque peak |", "|---|---|---|---|---|---|"]
    for name, p, r in (("made for linear springs", lin, on_nl), ("made for the sinh springs",
                                                                  own, on_own)):
        lines.append(f"| {name} | {p.duration:.4f} | {r.tracking_error:.2e} | "
                     f"{'yes' if r.settled else 'no'} | {r.peaks['motor_velocity']:.3f} | "
                     f"{r.peaks['motor_torque']:.3f} |")
    # T over a constant preset (both joints); each spring of the pair deflects by
    # h(tau_e) -+ p, so its bound |q - theta_i| <= 0.8 rad is |h(tau_e)| <= 0.8 - p
    ps = np.round(np.linspace(0.2, 0.75, 12), 3)
    Ts, peaks = [], []
    for p in ps:
        r = case.robot.with_springs([SinhSpring.antagonistic(QB_K, QB_A, float(p))] * 2)
        b = replace(case.bounds, elastic_deflection=ft.Bound.symmetric(0.8 - p))
        pl = ft.plan(r, case.path, b, "ed")
        Ts.append(pl.duration if pl.status is ft.Status.OPTIMAL else float("nan"))
        peaks.append(pl.verification.peak("elastic_deflection") if pl.b is not None
                     else float("nan"))
    best = int(np.nanargmin(Ts))
    lines += ["", "## T over the qbmove's constant stiffness preset p (both joints)", "",
              "Each spring of the pair deflects by h(tau_e) -+ p: its bound |q - theta_i| <= "
              "0.8 rad is the deflection bound |h(tau_e)| <= 0.8 - p.", "",
              "| p [rad] | K at rest [N m/rad] | T [s] | deflection peak / (0.8 - p) |",
              "|---|---|---|---|"]
    for p, T, pk in zip(ps, Ts, peaks):
        k0 = 2 * QB_K * QB_A * np.cosh(QB_A * p)
        lines.append(f"| {p:.3f} | {k0:.3f} | {T:.4f}{' (best)' if p == ps[best] else ''} | "
                     f"{pk:.3f} |")
    # local optima: with sinh springs the problem is no longer one with a single optimum
    lines += ["", "## Local optima (IPOPT from the default and 20 random starts, N = 150, no "
              "refinement; bench_multistart's study)", "",
              "| case | springs | default start T [s] | best T [s] | default - best [rel] | "
              "starts within 0.05 % of best | plan() T, banded [s] | plan() T, IPOPT [s] |",
              "|---|---|---|---|---|---|---|---|"]
    from bench_multistart import study
    for name in ("qb-2dof", "qb-2dof-vertical"):
        c = ft.load_case(name)
        for label, rob in (("linear", c.robot), ("qbmove sinh", c.robot.with_springs(
                [SinhSpring.antagonistic(QB_K, QB_A, p) for p in presets(c.robot.stiffness)]))):
            res = np.array(study(name, "ed", robot=rob)[1])
            fin = res[np.isfinite(res)]
            best = fin.min()
            pb = ft.plan(rob, c.path, c.bounds, "ed").duration
            pi = ft.plan(rob, c.path, c.bounds, "ed",
                         options=ft.PlanOptions(solver="ipopt")).duration
            lines.append(f"| {name} | {label} | {res[0]:.6f} | {best:.6f} | "
                         f"{(res[0] - best) / best:+.1e} | "
                         f"{int(np.sum(res <= best * (1 + 5e-4)))}/{res.size} | {pb:.6f} | "
                         f"{pi:.6f} |")
    write_section("springs", lines)
    _figure(case, lin, own, on_nl, on_own, ps, Ts)


def _figure(case, lin, own, on_nl, on_own, ps, Ts) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    executed_error_panel(ax[0], ((on_nl, lin, "plan for linear springs", "-"),
                                 (on_own, own, "plan for the sinh springs", "--")),
                         "executed on the qbmove's sinh springs")
    ax[1].plot(ps, Ts, "o-")
    ax[1].axhline(lin.duration, color="gray", ls=":", label="linear model, paper's K")
    ax[1].set_xlabel("constant preset p [rad]")
    ax[1].set_ylabel("T [s]")
    ax[1].set_title("ED on qb-2dof's path, sinh springs")
    ax[1].legend()
    fig.tight_layout()
    out = DOCS / "figures"
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "springs.png", dpi=110)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 7)
