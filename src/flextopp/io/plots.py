"""Figures: the paper's Fig. 3 for any plan (motor angle, velocity, torque and elastic
deflection with their bounds dashed), a side-by-side comparison of methods, and planned vs
executed signals (the paper's Figs. 4-6)."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any, Mapping

import numpy as np

from ..errors import MissingExtraError
from ..result import Plan, SampledTrajectory

try:
    # Figure objects with their own Agg canvas: no pyplot, so the caller's backend (a
    # notebook's, say) is neither read nor changed
    import matplotlib as _mpl
    from matplotlib.figure import Figure
except ImportError:  # pragma: no cover - depends on the installation
    _mpl = None  # type: ignore[assignment]

__all__ = ["plot_plan", "plot_comparison", "plot_executed"]

PANELS = (("motor_angle", "motor angle θ [rad]"), ("motor_velocity", "motor velocity θ̇ [rad/s]"),
          ("motor_torque", "motor torque τ_m [N·m]"),
          ("elastic_deflection", "deflection q − θ [rad]"))


def _figure(rows: int, cols: int, figsize: tuple[float, float]) -> tuple[Any, np.ndarray]:
    if _mpl is None:
        raise MissingExtraError("figures", "plots", "matplotlib")
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, np.atleast_2d(fig.subplots(rows, cols, squeeze=False))


def _draw_row(axes: Any, plan: Plan, tr: SampledTrajectory, x: str, title: str | None) -> None:
    xs = tr.s if x == "s" else tr.t
    colors = _mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (key, label) in zip(axes, PANELS):
        bound = plan.bounds.get(key)
        for i, name in enumerate(tr.joint_names):
            col = colors[i % len(colors)]
            ax.plot(xs, tr.signals[key][:, i], color=col, lw=1.4, label=name)
            if bound is not None:
                lo, hi = bound.at(tr.s)
                ax.plot(xs, lo[:, i], color=col, ls="--", lw=0.9)
                ax.plot(xs, hi[:, i], color=col, ls="--", lw=0.9)
        ax.set_ylabel(label)
        ax.set_xlabel("path coordinate s" if x == "s" else "time t [s]")
        ax.grid(alpha=0.3)
        if key in (plan.verification.constrained if plan.verification else ()):
            ax.set_title(("" if title is None else title + ": ") + "bounded", fontsize=9)
        elif title is not None:
            ax.set_title(title + ": not bounded", fontsize=9)
    axes[0].legend(fontsize=7, loc="best")


def plot_plan(plan: Plan, file: str | FsPath, *, x: str = "s", rate: float = 1000.0) -> None:
    """The paper's Fig. 3 for one plan; bounds dashed, one colour per joint."""
    tr = plan.sample(rate)
    fig, axes = _figure(1, 4, (16, 3.6))
    _draw_row(axes[0], plan, tr, x, f"{plan.method.name}, T = {plan.duration:.3f} s")
    fig.savefig(file, dpi=110)


def plot_comparison(plans: Mapping[str, Plan], file: str | FsPath, *, x: str = "s",
                    rate: float = 1000.0) -> None:
    """The paper's Fig. 3 a-c: one row per method."""
    fig, axes = _figure(len(plans), 4, (16, 3.3 * len(plans)))
    for row, (name, p) in zip(axes, plans.items()):
        _draw_row(row, p, p.sample(rate), x, f"{name}, T = {p.duration:.3f} s")
    fig.savefig(file, dpi=100)


def plot_executed(plan: Plan, executed: Mapping[str, np.ndarray], t_exec: np.ndarray,
                  file: str | FsPath, *, rate: float = 1000.0) -> None:
    """Planned (dashed) vs executed (solid) motor angle, velocity, torque and elastic torque
    against time, one row per joint (the paper's Figs. 4-6)."""
    tr = plan.sample(rate)
    keys = (("motor_angle", "θ [rad]"), ("motor_velocity", "θ̇ [rad/s]"),
            ("motor_torque", "τ_m [N·m]"), ("elastic_torque", "τ_e [N·m]"))
    n = len(tr.joint_names)
    fig, axes = _figure(n, 4, (16, 3.0 * n))
    for i, row in enumerate(axes):
        for ax, (key, label) in zip(row, keys):
            ax.plot(t_exec, executed[key][:, i], lw=1.4, label="executed")
            ax.plot(tr.t, tr.signals[key][:, i], ls="--", lw=1.2, label="planned")
            bound = plan.bounds.get(key)
            if bound is not None:
                # the bound along the planned motion (tabulated bounds vary with s)
                lo, hi = bound.at(tr.s)
                for v in (lo[:, i], hi[:, i]):
                    ax.plot(tr.t, v, color="grey", ls=":", lw=0.8)
            ax.set_ylabel(f"{tr.joint_names[i]} {label}")
            ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{plan.method.name}: planned vs executed")
    fig.savefig(file, dpi=100)
