"""Outputs of a plan: CSV, NPZ, ROS-style YAML, JSON and the text summary."""

from __future__ import annotations

import csv
import json
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ..core.quantities import COLUMN_PREFIXES, Quantity
from ..errors import import_extra
from ..trajectory import UNITS, bounds_spec
from ..result import Plan, SampledTrajectory

__all__ = ["columns", "headed_columns", "to_dataframe", "write_csv", "write_npz", "write_joint_trajectory_yaml", "ros_joint_names",
           "joint_trajectory_lines", "write_follow_joint_trajectory_goal",
           "summary_dict",
           "write_json", "summary_text", "summary_html", "boundary_states", "COLUMN_NAMES"]

#: the column prefix of each sampled signal (one table: core.quantities)
COLUMN_NAMES = COLUMN_PREFIXES


def _walk(traj: SampledTrajectory) -> list[tuple[str, str, str, np.ndarray]]:
    """(key, name, unit, column) of every column: ``q_1``, ``q:J1``, ``rad``, ... (units
    of a prismatic joint's columns in m and N)."""
    out = [(k, k, UNITS[k], getattr(traj, k)) for k in ("t", "s", "s_dot", "s_ddot")]
    names = [("q", "q", traj.q)] + [(COLUMN_NAMES[k], k, v) for k, v in traj.signals.items()
                                    if k in COLUMN_NAMES]
    n = traj.q.shape[1]
    prism = traj.prismatic or (False,) * n
    for prefix, key, arr in names:
        per_joint = arr.shape[1] == n or traj.motor_labels is None
        labels = ([str(i + 1) for i in range(n)] if per_joint else list(traj.motor_labels or ()))
        who = (list(traj.joint_names) if per_joint or traj.motor_names is None
               else list(traj.motor_names))
        for i in range(arr.shape[1]):
            j = i if per_joint else int(labels[i].split("_")[0]) - 1
            unit = UNITS[key]
            if prism[j]:
                unit = unit.replace("N*m", "N").replace("rad", "m")
            out.append((f"{prefix}_{labels[i]}", f"{prefix}:{who[i]}", unit, arr[:, i]))
    for key, (labs, unit) in traj.constraints.items():     # a constraint: per component
        arr = traj.signals[key]
        for i, lab in enumerate(labs):
            out.append((f"{key}_{i + 1}", f"{key}:{lab}", unit, arr[:, i]))
    return out


def columns(traj: SampledTrajectory) -> dict[str, np.ndarray]:
    """One column per signal and joint: t, s, s_dot, s_ddot, q_1, q_dot_1, ...,
    theta_1, theta_dot_1, theta_ddot_1, tau_m_1, tau_e_1, delta_1 (joints from 1); a
    joint's antagonistic pair has a motor-side column per motor, theta_1_m1, theta_1_m2, ...
    (and with nonlinear springs the link stiffness k_link_1, a pair's preset preset_1).
    These are the NPZ's keys; the CSV names them by joint (:func:`headed_columns`)."""
    return {key: arr for key, _, _, arr in _walk(traj)}


def headed_columns(traj: SampledTrajectory) -> dict[str, np.ndarray]:
    """The columns of :func:`columns` under the CSV's header: ``<signal>:<joint or motor>
    [<unit>]``, e.g. ``t [s]``, ``s [1]``, ``q:J1 [rad]``, ``theta_dot:J1.m2 [rad/s]``,
    ``tau_m:J2 [N*m]`` (SI; a prismatic joint's in m and N)."""
    return {f"{name} [{unit}]" if unit else name: arr for _, name, unit, arr in _walk(traj)}


def to_dataframe(traj: SampledTrajectory) -> Any:
    """A pandas DataFrame of the samples: index ``t`` (s), a column ``<signal>:<name>`` per
    signal and joint or motor (the CSV's, without units), ``attrs["units"]`` the unit of
    each column and ``attrs["metadata"]`` what the samples are of."""
    pd = import_extra("pandas", "a DataFrame of the samples", "batch")
    walk = _walk(traj)
    df = pd.DataFrame({name: arr for _, name, _, arr in walk[1:]},
                      index=pd.Index(traj.t, name="t"))
    df.attrs["units"] = {name: unit for _, name, unit, _ in walk}
    if traj.meta is not None:
        df.attrs["metadata"] = traj.meta
    return df


def write_csv(traj: SampledTrajectory, path: str | FsPath) -> None:
    """One row per sample under the header of :func:`headed_columns` (``pandas.read_csv``
    reads it as is; ``flextopp retime`` takes its ``q:<joint>`` columns as waypoints)."""
    cols = headed_columns(traj)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        w.writerows(np.column_stack(list(cols.values())).tolist())


def write_npz(traj: SampledTrajectory, path: str | FsPath) -> None:
    """The columns of :func:`columns`, ``joint_names`` and ``metadata``: a JSON text of what
    the samples are of (robot, joints, motors, method, status, T, springs, bounds, units;
    ``json.loads(str(np.load(f)["metadata"]))``)."""
    arrays: dict[str, Any] = {"joint_names": np.array(traj.joint_names), **columns(traj)}
    if traj.meta is not None:
        arrays["metadata"] = np.array(json.dumps(traj.meta))
    np.savez(path, **arrays)


def ros_joint_names(traj: SampledTrajectory, *, motor: bool = True,
                    motor_suffix: str = "_motor") -> list[str]:
    """The names of a JointTrajectory's columns: the joints' (link side), or each motor's,
    its joint's name with ``motor_suffix`` (a pair's two motors ``...1``, ``...2``)."""
    if not motor:
        return list(traj.joint_names)
    labels = traj.motor_labels or tuple(str(i + 1) for i in range(len(traj.joint_names)))
    out = []
    for lab in labels:
        j, _, m = lab.partition("_m")
        out.append(f"{traj.joint_names[int(j) - 1]}{motor_suffix}{m}")
    return out


def _duration(t: float, ros1: bool) -> str:
    sec = int(np.floor(t))
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return f"{{secs: {sec}, nsecs: {nsec}}}" if ros1 else f"{{sec: {sec}, nanosec: {nsec}}}"


def joint_trajectory_lines(traj: SampledTrajectory, *, motor: bool = True,
                           ros1: bool = False, motor_suffix: str = "_motor",
                           frame_id: str = "") -> list[str]:
    """The lines of :func:`write_joint_trajectory_yaml` (a JointTrajectory message)."""
    if motor:
        pos, vel, acc = (traj.signals[k] for k in ("motor_angle", "motor_velocity",
                                                   "motor_acceleration"))
        eff = traj.signals["motor_torque"]
    else:
        pos, vel, acc = traj.q, traj.signals["link_velocity"], \
            traj.signals["link_acceleration"]
        eff = None

    def row(v: np.ndarray) -> str:
        return "[" + ", ".join(f"{x:.10g}" for x in v) + "]"

    names = ros_joint_names(traj, motor=motor, motor_suffix=motor_suffix)
    stamp = "{secs: 0, nsecs: 0}" if ros1 else "{sec: 0, nanosec: 0}"
    lines = ["header:"] + (["  seq: 0"] if ros1 else []) + [
        f"  stamp: {stamp}", f"  frame_id: {json.dumps(frame_id)}",
        "joint_names: [" + ", ".join(json.dumps(j) for j in names) + "]", "points:"]
    for k, t in enumerate(traj.t):
        lines += [f"  - positions: {row(pos[k])}", f"    velocities: {row(vel[k])}",
                  f"    accelerations: {row(acc[k])}"]
        lines.append(f"    effort: {row(eff[k])}" if eff is not None else "    effort: []")
        lines.append(f"    time_from_start: {_duration(float(t), ros1)}")
    return lines


def write_follow_joint_trajectory_goal(traj: SampledTrajectory, path: str | FsPath, *,
                                       motor: bool = True, motor_suffix: str = "_motor",
                                       goal_time_tolerance: float = 0.0) -> None:
    """A ``control_msgs/action/FollowJointTrajectory`` goal in YAML, as
    ``ros2 action send_goal <controller>/follow_joint_trajectory
    control_msgs/action/FollowJointTrajectory "$(cat goal.yaml)"`` takes it: the
    JointTrajectory of :func:`write_joint_trajectory_yaml` as ``trajectory``, empty path and
    goal tolerances (the controller's own) and ``goal_time_tolerance`` (s)."""
    body = joint_trajectory_lines(traj, motor=motor, motor_suffix=motor_suffix)
    lines = ["trajectory:"] + ["  " + ln for ln in body] + [
        "path_tolerance: []", "goal_tolerance: []",
        f"goal_time_tolerance: {_duration(float(goal_time_tolerance), False)}"]
    FsPath(path).write_text("\n".join(lines) + "\n")


def write_joint_trajectory_yaml(traj: SampledTrajectory, path: str | FsPath, *,
                                motor: bool = True, ros1: bool = False,
                                motor_suffix: str = "_motor", frame_id: str = "") -> None:
    """A ``trajectory_msgs/msg/JointTrajectory`` in YAML, as ``ros2 topic pub`` and
    rosbags read it: ``header`` (``stamp`` {sec, nanosec} 0: start on receipt,
    ``frame_id``), ``joint_names``, and per sample positions, velocities, accelerations,
    effort and ``time_from_start`` ({sec, nanosec}, builtin_interfaces/Duration).  The
    motor side (``motor=True``) carries the motor references, their velocities and
    accelerations and the motor torque as effort (the feed-forward), named after the joints
    with ``motor_suffix`` (a pair's motors ``..._motor1``, ``..._motor2``); the link side the
    link angles, velocities and accelerations, effort empty.  ``ros1``: ROS 1's field names
    (``secs``/``nsecs``, a header ``seq``)."""
    lines = joint_trajectory_lines(traj, motor=motor, ros1=ros1, motor_suffix=motor_suffix,
                                   frame_id=frame_id)
    FsPath(path).write_text("\n".join(lines) + "\n")


def boundary_states(plan: Plan) -> dict[str, Any]:
    """``start`` and ``end``: {s, s_dot, s_ddot, s_dddot} of an end in motion, None at rest,
    and ``span``: [s0, s1], all in the coordinate of the path given to :func:`flextopp.plan`
    (a re-plan from s0 > 0 plans the part [s0, 1]; ``plan.start`` is in the coordinate of that
    part, every derivative divided by its length)."""
    s0, s1 = (float(x) for x in plan.span)
    L = s1 - s0
    out: dict[str, Any] = {}
    for which, st, s in (("start", plan.start, s0), ("end", plan.end, s1)):
        out[which] = None if st.is_rest else {
            "s": s, **{k: L * v for k, v in zip(("s_dot", "s_ddot", "s_dddot"),
                                                st.derivatives())}}
    out["span"] = [s0, s1]
    return out


def summary_dict(plan: Plan) -> dict[str, Any]:
    from .. import __version__
    out: dict[str, Any] = {
        "flextopp_version": __version__,
        "method": plan.method.name, "status": plan.status.value,
        "duration": plan.duration, "grid": plan.grid,
        "solve_seconds": plan.solve_seconds, "iterations": plan.iterations,
        "solver": plan.solver,
        "robot": plan.robot.name, "joints": plan.robot.joint_names,
        "springs": [s.to_spec() for s in plan.robot.springs],
        "message": plan.message,
        "duration_error": plan.duration_error,
        "duration_error_rel": (None if plan.duration_error is None
                               else plan.duration_error / plan.duration),
        "duration_error_note": plan.duration_error_note,
        "dense_tolerance": plan.dense_tolerance,
        "bounds": bounds_spec(plan),
        "constraints": [c.spec() for c in plan.constraints],
        **boundary_states(plan),
    }
    if plan.verification is not None:
        v = plan.verification
        out["peaks"] = {k: float(np.max(p)) for k, p in v.peaks.items()}
        out["peaks_per_joint"] = {k: p.tolist() for k, p in v.peaks.items()}
        if plan.robot.has_pairs:       # the motor-side quantities' columns: one per motor
            out["motors"] = plan.robot.motor_names
        out["constrained"] = list(v.constrained)
    if plan.certificate is not None:
        out["lower_bound"] = plan.certificate.lower_bound
        out["gap"] = plan.certificate.gap
        out["certificate"] = plan.certificate.as_dict()
    if plan.infeasibility is not None:
        inf = plan.infeasibility
        out["infeasibility"] = {"quantity": inf.quantity, "joint": inf.joint, "s": inf.s,
                                "s_end": inf.s_end, "s_worst": inf.s_worst,
                                "value": inf.value, "lower": inf.lower,
                                "upper": inf.upper, "violated": inf.violated,
                                "reason": inf.reason}
    return out



def write_json(plan: Plan, path: str | FsPath | None = None) -> str:
    text = json.dumps(summary_dict(plan), indent=2)
    if path is not None:
        FsPath(path).write_text(text + "\n")
    return text


def _error_text(plan: Plan) -> str:
    if plan.duration_error is None:
        if plan.duration_error_note is not None and plan.status.value == "optimal":
            return f" (error estimate unknown: {plan.duration_error_note})"
        return ""
    return (f" ± {plan.duration_error:.2g} s ({100 * plan.duration_error / plan.duration:.2g} % "
            f"estimated from a second grid)")


#: how the text summary names the iterations of each local solver
_ITERATIONS_OF = {"banded": "banded", "ipopt": "IPOPT"}


def summary_text(plan: Plan) -> str:
    lines = [f"method {plan.method.name} on {plan.robot.name}: status {plan.status.value}"]
    if not plan.robot.linear_springs:
        lines.append("  springs: " + "; ".join(f"{nm} {s.describe()}" for nm, s in
                                               zip(plan.robot.joint_names, plan.robot.springs)))
    if plan.b is None and plan.iterations == 0:
        lines.append("  no trajectory: decided before solving")
    else:
        lines.append(f"  duration T = {plan.duration:.6g} s{_error_text(plan)} (grid N = "
                     f"{plan.grid}, {plan.iterations} "
                     f"{_ITERATIONS_OF.get(plan.solver, 'solver')} iterations, "
                     f"{plan.solve_seconds:.3f} s)")
    ends = boundary_states(plan)
    if ends["start"] is not None or ends["end"] is not None or ends["span"] != [0.0, 1.0]:
        def state(d: dict[str, float] | None) -> str:
            return "rest" if d is None else (f"s_dot = {d['s_dot']:.6g}, s_ddot = "
                                             f"{d['s_ddot']:.6g}, s_dddot = {d['s_dddot']:.6g}")
        s0, s1 = ends["span"]
        lines.append(f"  s = {s0:.6g} .. {s1:.6g} of the path; start: {state(ends['start'])}; "
                     f"end: {state(ends['end'])}")
    if plan.certificate is not None:
        c = plan.certificate
        how = ("SCIP branch-and-bound" if c.solver == "global"
               else "convex relaxation, no branching")
        lines.append(f"  lower bound {c.lower_bound:.6g} s, gap {100 * c.gap:.3g} % "
                     f"({how}: {c.nodes} nodes, {c.seconds:.1f} s, {c.status})")
        if np.isfinite(plan.objective):
            lines.append(f"  objective {plan.objective:.6f} s: T by the grid's quadrature, "
                         f"which the bound and the gap are of (T above is integrated "
                         f"exactly)")
        if np.isfinite(c.incumbent):
            where = (" of the problem before the dense check added its points (the plan "
                     "solves it with them)" if c.before_refinement else "")
            lines.append(f"  SCIP's incumbent {c.incumbent:.6f} s (the live line's){where}")
    if plan.infeasibility is not None:
        lines.append(f"  infeasible: {plan.infeasibility}")
    if plan.verification is not None:
        v = plan.verification
        lines.append(f"  dense peaks |x|/bound ({v.points} points; * = bound of the "
                     f"method):")
        w = max([20] + [len(k) for k in v.peaks])
        for k, p in v.peaks.items():
            star = "*" if k in v.constrained else " "
            js = ", ".join(f"{x:.3f}" for x in p)
            names = plan.column_names(k)
            per = ("per component" if k in {c.name for c in plan.constraints} else
                   "per motor" if len(names) != plan.robot.n else "per joint")
            lines.append(f"   {star} {k:<{w}s} max {np.max(p):8.3f}   {per} [{js}]")
            if k in v.constrained:
                for i, rng in enumerate(v.active.get(k, [])):
                    if rng:
                        txt = ", ".join(f"{a:.3f}-{b:.3f}" if b > a else f"{a:.3f}"
                                        for a, b in rng[:6])
                        more = " ..." if len(rng) > 6 else ""
                        lines.append(f"{'':{w + 7}s}active on {names[i]} at s = {txt}{more}")
    return "\n".join(lines)


def summary_html(plan: Plan) -> str:
    """The summary as an HTML table (a notebook's rich display of a plan): status, T and its
    error estimate, grid, solver and effort, then the dense peaks |x| / bound per quantity and
    joint or motor (bold: a bound of the method; red: above 1 + the dense tolerance)."""
    from html import escape
    T = (f"{plan.duration:.6g} s{_error_text(plan)}" if plan.b is not None
         else "no trajectory")
    head = [("method", f"{plan.method.name} on {plan.robot.name}"),
            ("status", plan.status.value), ("T", T), ("grid N", str(plan.grid)),
            ("solver", f"{plan.solver}, {plan.iterations} iterations, "
                       f"{plan.solve_seconds:.3f} s")]
    if plan.infeasibility is not None:
        head.append(("infeasible", str(plan.infeasibility)))
    rows = "".join(f"<tr><th style='text-align:left'>{escape(k)}</th>"
                   f"<td style='text-align:left'>{escape(v)}</td></tr>" for k, v in head)
    out = [f"<table>{rows}</table>"]
    v = plan.verification
    if v is not None and v.peaks:
        width = max(len(plan.column_names(k)) for k in v.peaks)
        cells = ["<tr><th>peak |x| / bound</th>" + "".join(
            f"<th>{i + 1}</th>" for i in range(width)) + "<th>at t [s]</th></tr>"]
        for k, p in v.peaks.items():
            names = plan.column_names(k)
            bold = k in v.constrained
            tds = []
            for nm, x in zip(names, p):
                style = " style='color:#c00'" if bold and x > 1 + v.tolerance else ""
                val = f"<b>{x:.3f}</b>" if bold else f"{x:.3f}"
                tds.append(f"<td title='{escape(nm)}'{style}>{val}</td>")
            tds += ["<td></td>"] * (width - len(names))
            worst = int(np.argmax(p))
            when = v.where_t.get(k)
            at = "" if when is None else f"{float(when[worst]):.4g} ({escape(names[worst])})"
            cells.append(f"<tr><td style='text-align:left'>{escape(k)}</td>{''.join(tds)}"
                         f"<td>{at}</td></tr>")
        out.append(f"<table>{''.join(cells)}</table>")
    return "\n".join(out)
