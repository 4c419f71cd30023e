"""Stage 7 of the pipeline: the plan a user gets back, its verification and its exports."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from .constraints import Bounds, Method
from .dynamics import ProjectedDynamics, project_dynamics
from .path import EndClusteredPath
from .quantities import Quantity, evaluate, linear_form
from .robot import Robot
from .transcription import PiecewiseQuartic

__all__ = ["Status", "Infeasibility", "Verification", "SampledTrajectory", "Plan", "Certificate",
           "PEAK_TOLERANCE", "normalised"]

#: a plan whose dense peaks exceed 1 + PEAK_TOLERANCE of a bound of its method is flagged
PEAK_TOLERANCE = 0.005

#: the quantities reported in ``peaks`` (as in the paper's Table I), in this order
REPORTED = (Quantity.LINK_VELOCITY, Quantity.LINK_ACCELERATION, Quantity.LINK_JERK,
            Quantity.LINK_SNAP, Quantity.MOTOR_ANGLE, Quantity.MOTOR_VELOCITY,
            Quantity.MOTOR_TORQUE, Quantity.ELASTIC_DEFLECTION, Quantity.ELASTIC_TORQUE)


#: a bound counts as active where |x|/bound >= ACTIVE
ACTIVE = 0.995


def _ranges(s: np.ndarray, mask: np.ndarray, gap: float = 0.01) -> list[tuple[float, float]]:
    """Runs of ``mask`` as (s_start, s_end) pairs; runs closer than ``gap`` in s merge."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero((np.diff(idx) > 1) & (np.diff(s[idx]) > gap))
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return [(float(s[a]), float(s[b])) for a, b in zip(starts, ends)]


class Status(str, Enum):
    OPTIMAL = "optimal"                    #: solved, dense check within 1 + PEAK_TOLERANCE
    BOUND_EXCEEDED = "bound_exceeded"      #: solved, but a dense peak exceeds a bound
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    TIME_LIMIT = "time_limit"
    SOLVER_FAILURE = "solver_failure"


@dataclass(frozen=True)
class Infeasibility:
    """Where an infeasible problem fails: the bound, the joint and the path coordinate."""

    quantity: str
    joint: str
    s: float
    value: float
    lower: float
    upper: float
    reason: str

    @property
    def violated(self) -> bool:
        return not (self.lower <= self.value <= self.upper)

    def __str__(self) -> str:
        where = "outside" if self.violated else "closest to (no bound violated) its bound"
        return (f"{self.quantity} of joint {self.joint} at s = {self.s:.4g} is "
                f"{self.value:.6g}, {where} [{self.lower:.6g}, {self.upper:.6g}] "
                f"({self.reason})")


def normalised(value: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """|x| / bound generalised to asymmetric bounds: (x - mid) / half-width, so that
    <= 1 means within bounds; for symmetric bounds it is |x| / upper."""
    mid = 0.5 * (lower + upper)
    half = 0.5 * (upper - lower)
    return np.abs(value - mid) / half


#: dense resampling: points per grid interval everywhere, then FINE points per interval in
#: the intervals where a constrained quantity comes within NEAR of its bound (a narrow peak
#: between two coarse points is found there)
DENSE_POINTS = 10
FINE_POINTS = 40
NEAR = 0.98


def signals_at(b: PiecewiseQuartic, robot: Robot, path: EndClusteredPath,
               u: np.ndarray) -> tuple[dict[str, np.ndarray], ProjectedDynamics]:
    """Every signal at the re-timed coordinates u of the motion b(u), from fresh
    path-projected dynamics (and those dynamics)."""
    pd = project_dynamics(robot, path, u)
    st = b.states(u)
    return ({q.value: evaluate(linear_form(q, pd, robot.stiffness, robot.motor_inertia), *st)
             for q in Quantity}, pd)


def dense_resampling(b: PiecewiseQuartic, robot: Robot, path: EndClusteredPath,
                     bounds: Bounds, constrained: tuple[Quantity, ...]
                     ) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Points u, every signal there, and per point the largest normalised value of the
    constrained quantities: DENSE_POINTS per interval, refined to FINE_POINTS in the
    intervals where a constrained quantity is near its bound."""
    g = b.grid

    def worst(u: np.ndarray, vals: dict[str, np.ndarray]) -> np.ndarray:
        s = path.phi(u)
        r = np.zeros(u.size)
        for q in constrained:
            bound = bounds.get(q)
            if bound is not None:
                lo, hi = bound.at(s)
                r = np.maximum(r, normalised(vals[q.value], lo, hi).max(axis=1))
        return r

    u = np.unique(np.concatenate([np.linspace(g.u[j], g.u[j + 1], DENSE_POINTS + 1)
                                  for j in range(g.N)]))
    vals = signals_at(b, robot, path, u)[0]
    r = worst(u, vals)
    j, _ = g.locate(u)
    near = np.zeros(g.N, dtype=bool)
    hot = r > NEAR
    near[j[hot]] = True
    near[np.clip(j[hot] - 1, 0, g.N - 1)] = True          # nodes belong to both intervals
    if near.any():
        fine = np.concatenate([np.linspace(g.u[k], g.u[k + 1], FINE_POINTS + 1)
                               for k in np.flatnonzero(near)])
        u = np.unique(np.concatenate([u, fine]))
        vals = signals_at(b, robot, path, u)[0]
        r = worst(u, vals)
    return u, vals, r


@dataclass(frozen=True)
class Verification:
    """Peaks of every bounded quantity on a dense resampling, per joint."""

    peaks: dict[str, np.ndarray]          #: quantity -> (n,) max normalised value
    where_s: dict[str, np.ndarray]        #: quantity -> (n,) s of the peak
    constrained: tuple[str, ...]
    points: int
    #: quantity -> per joint, the s-intervals where the bound is active (|x|/bound >= 0.995)
    active: dict[str, list[list[tuple[float, float]]]] = field(default_factory=dict)

    def peak(self, quantity: Quantity | str) -> float:
        return float(np.max(self.peaks[Quantity(quantity).value]))

    @property
    def worst_constrained(self) -> tuple[str, float]:
        if not self.constrained:
            return ("", 0.0)
        q = max(self.constrained, key=lambda k: float(np.max(self.peaks[k])))
        return q, float(np.max(self.peaks[q]))

    @property
    def ok(self) -> bool:
        return self.worst_constrained[1] <= 1.0 + PEAK_TOLERANCE


@dataclass(frozen=True)
class SampledTrajectory:
    """A plan sampled on a uniform time grid; arrays are (len(t),) or (len(t), n), SI."""

    t: np.ndarray
    s: np.ndarray
    s_dot: np.ndarray
    s_ddot: np.ndarray
    q: np.ndarray
    signals: dict[str, np.ndarray]
    joint_names: tuple[str, ...]

    def columns(self) -> dict[str, np.ndarray]:
        """One column per signal and joint: t, s, s_dot, s_ddot, q_1, q_dot_1, ...,
        theta_1, theta_dot_1, theta_ddot_1, tau_m_1, tau_e_1, delta_1 (joints from 1)."""
        cols: dict[str, np.ndarray] = {"t": self.t, "s": self.s, "s_dot": self.s_dot,
                                       "s_ddot": self.s_ddot}
        names = [("q", self.q)] + [(COLUMN_NAMES[k], v) for k, v in self.signals.items()
                                   if k in COLUMN_NAMES]
        for prefix, arr in names:
            for i in range(arr.shape[1]):
                cols[f"{prefix}_{i + 1}"] = arr[:, i]
        return cols

    def to_csv(self, path: str | FsPath) -> None:
        cols = self.columns()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(cols))
            w.writerows(np.column_stack(list(cols.values())).tolist())

    def to_npz(self, path: str | FsPath) -> None:
        np.savez(path, joint_names=np.array(self.joint_names), **self.columns())

    def to_joint_trajectory_yaml(self, path: str | FsPath, *, motor: bool = True) -> None:
        """A ROS-style ``trajectory_msgs/JointTrajectory`` in YAML: positions, velocities,
        accelerations (and efforts = motor torque feed-forward) of the motor references
        (``motor=True``) or of the links, with ``time_from_start``."""
        if motor:
            pos, vel, acc = (self.signals[k] for k in ("motor_angle", "motor_velocity",
                                                       "motor_acceleration"))
            eff = self.signals["motor_torque"]
        else:
            pos, vel, acc = self.q, self.signals["link_velocity"], \
                self.signals["link_acceleration"]
            eff = None

        def row(v: np.ndarray) -> str:
            return "[" + ", ".join(f"{x:.10g}" for x in v) + "]"

        lines = ["header:", "  frame_id: ''", "joint_names: ["
                 + ", ".join(f"'{j}'" for j in self.joint_names) + "]", "points:"]
        for k, t in enumerate(self.t):
            secs = int(np.floor(t))
            nsecs = int(round((t - secs) * 1e9))
            if nsecs >= 1_000_000_000:
                secs, nsecs = secs + 1, nsecs - 1_000_000_000
            lines += [f"  - positions: {row(pos[k])}", f"    velocities: {row(vel[k])}",
                      f"    accelerations: {row(acc[k])}"]
            lines.append(f"    effort: {row(eff[k])}" if eff is not None else "    effort: []")
            lines.append(f"    time_from_start: {{secs: {secs}, nsecs: {nsecs}}}")
        FsPath(path).write_text("\n".join(lines) + "\n")


COLUMN_NAMES = {
    Quantity.LINK_VELOCITY.value: "q_dot", Quantity.LINK_ACCELERATION.value: "q_ddot",
    Quantity.LINK_JERK.value: "q_dddot", Quantity.LINK_SNAP.value: "q_ddddot",
    Quantity.MOTOR_ANGLE.value: "theta", Quantity.MOTOR_VELOCITY.value: "theta_dot",
    Quantity.MOTOR_ACCELERATION.value: "theta_ddot", Quantity.MOTOR_TORQUE.value: "tau_m",
    Quantity.ELASTIC_TORQUE.value: "tau_e", Quantity.ELASTIC_DEFLECTION.value: "delta",
}


@dataclass(frozen=True)
class Certificate:
    """A lower bound on T for the transcribed problem, and what produced it.

    ``gap = (objective - lower_bound) / objective`` with ``objective`` the plan's NLP
    objective (the quadrature of T that the bound is about); ``solver`` is ``"relaxation"``
    (convex relaxation only, no branching) or ``"global"`` (SCIP's branch-and-bound)."""

    solver: str
    lower_bound: float
    gap: float
    root_bound: float
    nodes: int
    seconds: float
    status: str

    def as_dict(self) -> dict[str, Any]:
        return {"solver": self.solver, "lower_bound": self.lower_bound, "gap": self.gap,
                "root_bound": self.root_bound, "nodes": self.nodes,
                "seconds": self.seconds, "status": self.status}


@dataclass(frozen=True, eq=False)
class Plan:
    """The result of :func:`flextopp.plan`."""

    method: Method
    status: Status
    duration: float                       #: s, true time of the returned b(u)
    robot: Robot = field(repr=False)
    path: EndClusteredPath = field(repr=False)
    bounds: Bounds = field(repr=False)
    constrained: tuple[Quantity, ...]
    b: PiecewiseQuartic | None = field(repr=False)
    solve_seconds: float
    iterations: int
    message: str
    infeasibility: Infeasibility | None = None
    verification: Verification | None = field(default=None, repr=False)
    objective: float = float("nan")       #: the NLP objective (quadrature of T)
    certificate: Certificate | None = None  #: lower bound and gap (global / --bound)

    @property
    def lower_bound(self) -> float | None:
        return None if self.certificate is None else self.certificate.lower_bound

    @property
    def gap(self) -> float | None:
        return None if self.certificate is None else self.certificate.gap

    @property
    def grid(self) -> int:
        return 0 if self.b is None else self.b.grid.N

    @property
    def ok(self) -> bool:
        return self.status is Status.OPTIMAL

    def grid_solution(self) -> dict[str, np.ndarray]:
        """The solution at the grid nodes: re-timed coordinate u and its b~, a1..a3, and the
        paper's variables on the original path, s, b = s_dot^2 and alpha1 = 2 s_ddot."""
        if self.b is None:
            raise ValueError(f"plan has no trajectory (status {self.status.value})")
        u = self.b.grid.u
        bt, a1, a2, a3 = self.b.states(u)
        f1, f2 = self.path.phi(u, 1), self.path.phi(u, 2)
        s_dot = f1 * np.sqrt(np.maximum(bt, 0.0))
        s_ddot = f2 * bt + f1 * a1 / 2
        return {"u": u, "b_u": bt, "a1_u": a1, "a2_u": a2, "a3_u": a3, "s": self.path.phi(u),
                "s_dot": s_dot, "b": s_dot**2, "alpha1": 2 * s_ddot,
                "t": self.b.time_at_nodes()}

    # ------------------------------------------------------------------ evaluation

    def verify(self, resampled: tuple[np.ndarray, dict[str, np.ndarray]] | None = None
               ) -> Verification:
        """Recompute every bounded quantity on a dense resampling (:func:`dense_resampling`:
        fresh path-projected dynamics and the continuous b(u), not the solver's variables);
        report peak normalised values per quantity and joint.  ``resampled`` passes a
        resampling already computed for this plan's b."""
        if self.b is None:
            raise ValueError("plan has no trajectory")
        u, vals = resampled if resampled is not None else dense_resampling(
            self.b, self.robot, self.path, self.bounds, self.constrained)[:2]
        s = self.path.phi(u)
        peaks, where, active = {}, {}, {}
        for q in tuple(dict.fromkeys(REPORTED + (Quantity.RIGID_TORQUE,) + self.constrained)):
            bound = self.bounds.get(q)
            if bound is None:
                continue
            lo, hi = bound.at(s)
            r = normalised(vals[q.value], lo, hi)
            peaks[q.value] = r.max(axis=0)
            where[q.value] = s[np.argmax(r, axis=0)]
            active[q.value] = [_ranges(s, r[:, i] >= ACTIVE) for i in range(r.shape[1])]
        return Verification(peaks=peaks, where_s=where,
                            constrained=tuple(q.value for q in self.constrained
                                              if q.value in peaks), points=u.size,
                            active=active)

    def sample(self, rate: float = 1000.0) -> SampledTrajectory:
        """The trajectory on a uniform time grid at ``rate`` Hz (last sample at T)."""
        if self.b is None:
            raise ValueError(f"plan has no trajectory (status {self.status.value})")
        if not np.isfinite(rate) or rate <= 0:
            from .errors import InvalidInputError
            raise InvalidInputError("rate", "sampling rate must be positive (Hz)", value=rate)
        T = self.duration
        t = np.arange(0.0, T, 1.0 / rate)
        t = np.append(t, T) if t[-1] < T - 1e-12 else t
        u = self.b.u_of_t(t)
        vals, pd = signals_at(self.b, self.robot, self.path, u)
        b, a1 = self.b.states(u)[:2]
        f1, f2 = self.path.phi(u, 1), self.path.phi(u, 2)
        s = self.path.phi(u)
        s_dot = f1 * np.sqrt(np.maximum(b, 0.0))
        s_ddot = f2 * b + f1 * a1 / 2
        return SampledTrajectory(t=t, s=s, s_dot=s_dot, s_ddot=s_ddot, q=pd.q, signals=vals,
                                 joint_names=tuple(self.robot.joint_names))

    # ------------------------------------------------------------------ reporting
    def summary_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "method": self.method.name, "status": self.status.value,
            "duration": self.duration, "grid": self.grid,
            "solve_seconds": self.solve_seconds, "iterations": self.iterations,
            "robot": self.robot.name, "joints": self.robot.joint_names,
            "message": self.message,
        }
        if self.verification is not None:
            v = self.verification
            out["peaks"] = {k: float(np.max(p)) for k, p in v.peaks.items()}
            out["peaks_per_joint"] = {k: p.tolist() for k, p in v.peaks.items()}
            out["constrained"] = list(v.constrained)
        if self.certificate is not None:
            out["lower_bound"] = self.certificate.lower_bound
            out["gap"] = self.certificate.gap
            out["certificate"] = self.certificate.as_dict()
        if self.infeasibility is not None:
            inf = self.infeasibility
            out["infeasibility"] = {"quantity": inf.quantity, "joint": inf.joint, "s": inf.s,
                                    "value": inf.value, "lower": inf.lower,
                                    "upper": inf.upper, "violated": inf.violated,
                                    "reason": inf.reason}
        return out

    def to_json(self, path: str | FsPath | None = None) -> str:
        text = json.dumps(self.summary_dict(), indent=2)
        if path is not None:
            FsPath(path).write_text(text + "\n")
        return text

    def summary(self) -> str:
        lines = [f"method {self.method.name} on {self.robot.name}: status {self.status.value}",
                 f"  duration T = {self.duration:.6g} s (grid N = {self.grid}, "
                 f"{self.iterations} IPOPT iterations, {self.solve_seconds:.3f} s)"]
        if self.certificate is not None:
            c = self.certificate
            how = ("SCIP branch-and-bound" if c.solver == "global"
                   else "convex relaxation, no branching")
            lines.append(f"  lower bound {c.lower_bound:.6g} s, gap {100 * c.gap:.3g} % "
                         f"({how}: {c.nodes} nodes, {c.seconds:.1f} s, {c.status})")
        if self.infeasibility is not None:
            lines.append(f"  infeasible: {self.infeasibility}")
        if self.verification is not None:
            v = self.verification
            lines.append(f"  dense peaks |x|/bound ({v.points} points; * = bound of the "
                         f"method):")
            names = self.robot.joint_names
            for k, p in v.peaks.items():
                star = "*" if k in v.constrained else " "
                js = ", ".join(f"{x:.3f}" for x in p)
                lines.append(f"   {star} {k:<20s} max {np.max(p):8.3f}   per joint [{js}]")
                if k in v.constrained:
                    for i, rng in enumerate(v.active.get(k, [])):
                        if rng:
                            txt = ", ".join(f"{a:.3f}-{b:.3f}" if b > a else f"{a:.3f}"
                                            for a, b in rng[:6])
                            more = " ..." if len(rng) > 6 else ""
                            lines.append(f"{'':27s}active on {names[i]} at s = {txt}{more}")
        return "\n".join(lines)
