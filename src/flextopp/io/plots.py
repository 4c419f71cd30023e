"""Figures: the paper's Fig. 3 for any plan (motor angle, velocity, torque and elastic
deflection with their bounds dashed), a side-by-side comparison of methods, planned vs
executed signals (the paper's Figs. 4-6), and a batch's T and peaks against a swept value
(docs/batch.md)."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import InvalidInputError, MissingExtraError
from ..result import Plan, SampledTrajectory

try:
    # Figure objects with their own Agg canvas: no pyplot, so the caller's backend (a
    # notebook's, say) is neither read nor changed
    import matplotlib as _mpl
    from matplotlib.figure import Figure
except ImportError:  # pragma: no cover - depends on the installation
    _mpl = None  # type: ignore[assignment]

__all__ = ["plan_figure", "plot_plan", "plot_comparison", "plot_executed", "plot_sweep"]

PANELS = (("motor_angle", "motor angle θ [rad]"), ("motor_velocity", "motor velocity θ̇ [rad/s]"),
          ("motor_torque", "motor torque τ_m [N·m]"),
          ("elastic_deflection", "deflection q − θ [rad]"))
PANEL_KEYS = frozenset(k for k, _ in PANELS)


def _figure(rows: int, cols: int, figsize: tuple[float, float]) -> tuple[Any, np.ndarray]:
    if _mpl is None:
        raise MissingExtraError("figures", "plots", "matplotlib")
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, np.atleast_2d(fig.subplots(rows, cols, squeeze=False))


def _motor_columns(tr: SampledTrajectory, key: str) -> list[tuple[int, int, str, str]]:
    """(column, joint, name, line style) of each column of signal ``key``: one per joint,
    or for a motor-side signal of a robot with antagonistic pairs one per motor (a pair's
    second motor dash-dotted)."""
    n = len(tr.joint_names)
    width = tr.signals[key].shape[1]
    if width == n or tr.motor_labels is None or tr.motor_names is None:
        return [(i, i, nm, "-") for i, nm in enumerate(tr.joint_names)]
    out = []
    for c, (lab, nm) in enumerate(zip(tr.motor_labels, tr.motor_names)):
        j = int(lab.split("_")[0]) - 1
        out.append((c, j, nm, "-." if lab.endswith("_m2") else "-"))
    return out


def _panels(tr: SampledTrajectory) -> tuple[tuple[str, str], ...]:
    """PANELS, the link stiffness where the springs are nonlinear, and a pair's preset
    where it changes along the motion."""
    out: tuple[tuple[str, str], ...] = PANELS
    if "link_stiffness" in tr.signals:
        out = out + (("link_stiffness", "link stiffness ψ'(θ − q) [N·m/rad]"),)
    pre = tr.signals.get("preset")
    if pre is not None and np.any(np.nanmax(pre, axis=0) > np.nanmin(pre, axis=0)):
        out = out + (("preset", "stiffness preset p [rad]"),)
    return out


def _draw_row(axes: Any, plan: Plan, tr: SampledTrajectory, x: str, title: str | None) -> None:
    xs = tr.s if x == "s" else tr.t
    colors = _colors()
    for ax, (key, label) in zip(axes, _panels(tr)):
        bound = plan.bounds.get(key) if key in PANEL_KEYS else None
        lo, hi = bound.at(tr.s) if bound is not None else (None, None)
        for c, j, name, style in _motor_columns(tr, key):
            col = colors[j % len(colors)]
            ax.plot(xs, tr.signals[key][:, c], color=col, lw=1.4, ls=style, label=name)
            if lo is not None and hi is not None and style == "-":
                ax.plot(xs, lo[:, j], color=col, ls="--", lw=0.9)
                ax.plot(xs, hi[:, j], color=col, ls="--", lw=0.9)
        ax.set_ylabel(label)
        ax.set_xlabel("path coordinate s" if x == "s" else "time t [s]")
        ax.grid(alpha=0.3)
        if key in (plan.verification.constrained if plan.verification else ()):
            ax.set_title(("" if title is None else title + ": ") + "bounded", fontsize=9)
        elif title is not None:
            ax.set_title(title + ": " + ("not bounded" if key in PANEL_KEYS else "along "
                                         "the motion"), fontsize=9)


def _colors() -> list[str]:
    return list(_mpl.rcParams["axes.prop_cycle"].by_key()["color"])


def _legend(fig: Any, tr: SampledTrajectory) -> None:
    """One legend for the figure, below the panels (it covers no curve): each joint's or
    motor's line in its colour (a pair's second motor dash-dotted), then each joint's bound,
    dashed in the same colour."""
    from matplotlib.lines import Line2D
    colors = _colors()
    cols = _motor_columns(tr, "motor_angle")
    handles = []
    for j, joint in enumerate(tr.joint_names):     # one legend column per joint
        col = colors[j % len(colors)]
        handles += [Line2D([], [], color=col, lw=1.4, ls=style, label=name)
                    for _, jj, name, style in cols if jj == j]
        handles.append(Line2D([], [], color=col, lw=0.9, ls="--", label=f"{joint} bound"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(tr.joint_names), 8),
               fontsize=8, frameon=False)


def _axis(x: str) -> str:
    if x not in ("s", "t"):
        raise InvalidInputError("x", "the figure's axis is 's' (path coordinate) or 't' "
                                "(time)", value=x)
    return x


def plan_figure(plan: Plan, *, x: str = "s", rate: float = 1000.0) -> Any:
    """The paper's Fig. 3 for one plan, a matplotlib Figure: against the path coordinate
    (``x="s"``) or time (``x="t"``); bounds dashed, one colour per joint, the legend below
    the panels."""
    x = _axis(x)
    tr = plan.sample(rate)
    k = len(_panels(tr))
    fig, axes = _figure(1, k, (4 * k, 4.0))
    _draw_row(axes[0], plan, tr, x, f"{plan.method.name}, T = {plan.duration:.3f} s")
    _legend(fig, tr)
    return fig


def plot_plan(plan: Plan, file: str | FsPath, *, x: str = "s", rate: float = 1000.0) -> None:
    """:func:`plan_figure` written to ``file``."""
    plan_figure(plan, x=x, rate=rate).savefig(file, dpi=110)


def plot_comparison(plans: Mapping[str, Plan], file: str | FsPath, *, x: str = "s",
                    rate: float = 1000.0) -> None:
    """The paper's Fig. 3 a-c: one row per method (against s or, ``x="t"``, time)."""
    x = _axis(x)
    samples = {name: p.sample(rate) for name, p in plans.items()}
    k = max(len(_panels(tr)) for tr in samples.values())
    fig, axes = _figure(len(plans), k, (4 * k, 3.3 * len(plans) + 0.5))
    for row, (name, p) in zip(axes, plans.items()):
        _draw_row(row, p, samples[name], x, f"{name}, T = {p.duration:.3f} s")
    _legend(fig, next(iter(samples.values())))
    fig.savefig(file, dpi=100)


def plot_executed(plan: Plan, executed: Mapping[str, np.ndarray], t_exec: np.ndarray,
                  file: str | FsPath, *, rate: float = 1000.0,
                  executed_joints: np.ndarray | None = None) -> None:
    """Planned (dashed) vs executed (solid) motor angle, velocity, torque and elastic torque
    against time, one row per joint (the paper's Figs. 4-6).  ``executed_joints``: the joint
    of each executed motor column where the plant has other motors than the plan (a
    one-motor plan run on an antagonistic pair, :attr:`SimulationResult.motor_joints`)."""
    tr = plan.sample(rate)
    keys = (("motor_angle", "θ [rad]"), ("motor_velocity", "θ̇ [rad/s]"),
            ("motor_torque", "τ_m [N·m]"), ("elastic_torque", "τ_e [N·m]"))
    n = len(tr.joint_names)
    fig, axes = _figure(n, 4, (16, 3.0 * n))
    for i, row in enumerate(axes):
        for ax, (key, label) in zip(row, keys):
            ex = executed[key]
            own = ex.shape[1] == tr.signals[key].shape[1] or executed_joints is None
            for c, j, name, style in _motor_columns(tr, key):
                if j != i:
                    continue
                tag = "" if name == tr.joint_names[i] else f" {name}"
                if own:
                    ax.plot(t_exec, ex[:, c], lw=1.4, label="executed" + tag)
                ax.plot(tr.t, tr.signals[key][:, c], ls="--", lw=1.2, label="planned" + tag)
            if not own:
                assert executed_joints is not None
                mine = np.flatnonzero(np.asarray(executed_joints) == i)
                for k, col in enumerate(mine.tolist()):
                    ax.plot(t_exec, ex[:, col], lw=1.4, label=f"executed motor {k + 1}")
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


SWEEP_PANELS = (("T", "duration T [s]"),
                ("peak_motor_torque", "peak motor torque |τ_m| / bound"),
                ("peak_motor_velocity", "peak motor velocity |θ̇| / bound"))


def plot_sweep(results: Any, file: str | FsPath, *, x: str = "robot.stiffness_scale",
               by: str | Sequence[str] = "method", title: str | None = None) -> None:
    """T, peak motor torque and peak motor velocity (dense |x|/bound) of a batch against the
    swept value ``x``, one line per group of ``by`` (columns of the results table, e.g.
    ``"method"``).  Optimal cases are filled markers, planned cases over a bound hollow
    ones; cases without a plan (infeasible, failed) are crosses at the foot of each panel.
    ``results``: a DataFrame of :func:`flextopp.plan_many` / :func:`flextopp.read_results`.
    """
    keys = [by] if isinstance(by, str) else list(by)
    missing = [c for c in [x, *keys, "status", *(k for k, _ in SWEEP_PANELS)]
               if c not in results.columns]
    if missing:
        raise InvalidInputError("results", f"no column {missing[0]!r}; columns: "
                                f"{list(results.columns)}", value=missing[0])
    fig, axes = _figure(1, len(SWEEP_PANELS), (5.2 * len(SWEEP_PANELS), 4.0))
    colors = _colors()
    groups: dict[tuple[Any, ...], Any] = {}
    for g, sub in results.groupby(keys, sort=False, dropna=False):
        groups[g if isinstance(g, tuple) else (g,)] = sub
    xs = np.asarray(results[x], dtype=float)
    log_x = bool(np.all(xs[np.isfinite(xs)] > 0)) and np.nanmax(xs) >= 8 * np.nanmin(xs)
    for gi, (g, sub) in enumerate(groups.items()):
        sub = sub.sort_values(x)
        col = colors[gi % len(colors)]
        label = ", ".join(str(v) if k == "method" else f"{k} = {v}"
                          for k, v in zip(keys, g))
        status = sub["status"].to_numpy()
        planned = np.isin(status, ("optimal", "bound_exceeded"))
        optimal = status == "optimal"
        sx = np.asarray(sub[x], dtype=float)
        for ax, (key, _) in zip(axes[0], SWEEP_PANELS):
            y = np.asarray(sub[key], dtype=float)
            ax.plot(sx[planned], y[planned], color=col, lw=1.2,
                    label=label if key == "T" else None)
            ax.plot(sx[optimal], y[optimal], "o", color=col, ms=5)
            over = planned & ~optimal
            ax.plot(sx[over], y[over], "o", color=col, ms=5, mfc="none")
            if (~planned).any():
                ax.plot(sx[~planned], np.full((~planned).sum(), 0.03), "x", color=col, ms=7,
                        transform=ax.get_xaxis_transform(), clip_on=False)
    ticks = np.unique(xs[np.isfinite(xs)])
    for ax, (key, ylabel) in zip(axes[0], SWEEP_PANELS):
        if log_x:
            ax.set_xscale("log")
            from matplotlib.ticker import FuncFormatter, LogLocator
            if ticks.size <= 6:         # the swept values themselves, as plain numbers
                ax.set_xticks(ticks, [f"{v:g}" for v in ticks])
            else:                       # scale factors: 0.25, 0.5, 1, 2, 4 ...
                ax.xaxis.set_major_locator(LogLocator(base=2))
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.minorticks_off()
        ax.set_xlabel(x)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
        if key != "T":
            ax.set_yscale("log")
            ax.axhline(1.0, color="k", ls="--", lw=0.8, label="bound")
            ax.legend(fontsize=8, loc="best")
    axes[0, 0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.savefig(file, dpi=110)
