"""The paper's Tables I and II on the built-in qb-2dof case (``flextopp reproduce``)."""

from __future__ import annotations

import sys

from ..cases import load_case
from ..core.constraints import Method
from ..options import PlanOptions
from ..planner import plan
from ..result import Plan
from ..simulation import SimulationOptions, simulate

__all__ = ["reproduce_table", "reproduce_simulated", "progress", "PAPER_TABLE_I",
           "PAPER_TABLE_II"]


def progress(msg: str) -> None:
    """One progress line on stderr (stdout stays clean for --json); the command line's
    too."""
    print(f"[flextopp] {msg}", file=sys.stderr, flush=True)


PAPER_TABLE_I = {  # T [s], max theta/bar, max theta_dot/bar, max tau_m/bar
    "R": (0.39, 0.43, 83.0, 532.0), "IC": (1.03, 0.45, 0.70, 0.27),
    "ED": (0.70, 0.41, 1.0, 1.0)}


def reproduce_table(grid: int = 150) -> tuple[str, dict[str, Plan]]:
    case = load_case("qb-2dof")
    plans = {}
    for m in (Method.R, Method.IC, Method.ED):
        progress(f"Table I: planning {m.name} ...")
        plans[m.name] = plan(case.robot, case.path, case.bounds, m,
                             options=PlanOptions(grid=grid))
    lines = ["Table I on qb-2dof (planned; peaks of |x|/bound on a dense resampling)",
             _table_head()]
    for name, p in plans.items():
        v = p.verification
        if v is None:
            lines.append(f"{name:<7}{'-':>9}  status {p.status.value}")
            continue
        lines.append(_table_row(name, p.duration, v.peak("motor_angle"),
                                v.peak("motor_velocity"), v.peak("motor_torque"),
                                PAPER_TABLE_I[name], p.status.value))
    lines.append("The paper's link masses are unknown; this uses the example-robot-data 2R "
                 "model (docs/reference-robots.md).")
    return "\n".join(lines), plans


PAPER_TABLE_II = {"R": (0.39, 0.45, 2.25, 2.42), "IC": (1.03, 0.45, 0.76, 0.38),
                  "ED": (0.70, 0.45, 0.99, 0.98)}


def _table_head() -> str:
    return (f"{'method':<7}{'T [s]':>9}{'paper':>8}  {'max th/th_':>11}{'paper':>7}  "
            f"{'max thd/thd_':>13}{'paper':>7}  {'max tau/tau_':>13}{'paper':>7}  status")


def _table_row(name: str, T: float, a: float, v: float, t: float,
               paper: tuple[float, float, float, float], status: str) -> str:
    Ts = f"{T:>9.4f}" if T >= 0 else f"{'>' + format(-T, '.2f'):>9}"   # T < 0: not settled
    return (f"{name:<7}{Ts}{paper[0]:>8.2f}  {a:>11.3f}{paper[1]:>7.2f}  "
            f"{v:>13.3f}{paper[2]:>7.2f}  {t:>13.3f}{paper[3]:>7.2f}  {status}")


def reproduce_simulated(plans: dict[str, Plan], opts: SimulationOptions) -> str:
    lines = ["Table II on qb-2dof (executed on the simulated elastic robot: PD on the motor "
             "angles + torque feed-forward; T '>x': the link has not settled within 1 mrad "
             "of the goal by t = x)", _table_head() + "  link err [rad]"]
    for name, p in plans.items():
        if p.b is None:
            continue
        progress(f"Table II: simulating {name} ...")
        r = simulate(p, opts)
        lines.append(_table_row(name, r.duration if r.settled else -r.t[-1],
                                r.peaks["motor_angle"],
                                r.peaks["motor_velocity"], r.peaks["motor_torque"],
                                PAPER_TABLE_II[name], "executed")
                     + f"  {r.tracking_error:.2e}")
    return "\n".join(lines)
