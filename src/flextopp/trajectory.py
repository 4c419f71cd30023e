"""The motion of a plan: every signal at any re-timed coordinate, sampling in time."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .core.dynamics import ProjectedDynamics, project_dynamics
from .core.elastic import evaluate_any, robot_signals
from .core.quantities import COLUMN_PREFIXES, Quantity
from .errors import InvalidInputError
from .model.robot import Robot
from .path import EndClusteredPath
from .result import Plan, SampledTrajectory
from .transcription.quartic import PiecewiseQuartic

__all__ = ["signals_at", "sample_plan", "trajectory_at", "sampled", "motor_labels",
           "bounds_spec", "UNITS", "evaluate", "ALIASES"]


def signals_at(b: PiecewiseQuartic, robot: Robot, path: EndClusteredPath,
               u: np.ndarray, *, stencil: int = 7
               ) -> tuple[dict[str, np.ndarray], ProjectedDynamics]:
    """Every signal at the re-timed coordinates u of the motion b(u), from fresh
    path-projected dynamics (and those dynamics; ``stencil`` of their derivatives: 7 points
    for ~1e-10, 3 for ~1e-6 relative, :data:`flextopp.core.dynamics.STENCILS`)."""
    pd = project_dynamics(robot, path, u, stencil=stencil)
    return robot_signals(pd, robot, *b.states(u)), pd


def sample_plan(plan: Plan, rate: float = 1000.0) -> SampledTrajectory:
    """The trajectory on a uniform time grid at ``rate`` Hz (last sample at T)."""
    _has_motion(plan)
    if not np.isfinite(rate) or rate <= 0:
        raise InvalidInputError("rate", "sampling rate must be positive (Hz)", value=rate)
    T = plan.duration
    t = np.arange(0.0, T, 1.0 / rate)
    t = np.append(t, T) if t[-1] < T - 1e-12 else t
    return trajectory_at(plan, t)


def _has_motion(plan: Plan) -> None:
    if plan.b is None:
        raise InvalidInputError("plan", f"plan has no trajectory (status "
                                f"{plan.status.value})")


#: times this far outside [0, T] (relative to T) are taken as its ends (round-off of a
#: caller's own t = k dt); farther is an error
TIME_SLACK = 1e-12


def trajectory_at(plan: Plan, t: float | np.ndarray) -> SampledTrajectory:
    """Every signal at the times ``t`` (s; a number or an array, each in [0, T]): s(t) by
    inverting t(u) of the plan's b(u) to round-off, then each signal from its canonical form
    at that point and fresh path-projected dynamics there (no interpolation between
    samples).  The arrays have one row per time."""
    _has_motion(plan)
    bq = plan.b
    assert bq is not None
    T = plan.duration
    tt = np.atleast_1d(np.asarray(t, dtype=float)).ravel()
    bad = ~np.isfinite(tt) | (tt < -TIME_SLACK * T) | (tt > T * (1 + TIME_SLACK))
    if bad.any():
        raise InvalidInputError("t", f"time outside the plan's [0, T] = [0, {T:.6g}] s",
                                value=float(tt[np.flatnonzero(bad)[0]]))
    tt = np.clip(tt, 0.0, T)
    u = bq.u_of_t(tt)
    vals, pd = signals_at(bq, plan.robot, plan.path, u)
    states = bq.states(u)
    for c in plan.constraints:         # the user's and Cartesian constraints' values
        vals[c.name] = evaluate_any([c.coefficients(plan.robot, pd)], *states)[0]
    b, a1 = states[:2]
    f1, f2 = plan.path.phi(u, 1), plan.path.phi(u, 2)
    # s of the path given to plan(): a re-plan covers its part span = [s0, s1]
    s0, s1 = plan.span
    L = s1 - s0
    s = s0 + L * plan.path.phi(u)
    s_dot = L * f1 * np.sqrt(np.maximum(b, 0.0))
    s_ddot = L * (f2 * b + f1 * a1 / 2)
    return sampled(plan.robot, tt, s, s_dot, s_ddot, pd.q, vals, meta=_meta(plan),
                   constraints={c.name: (tuple(c.labels), c.unit) for c in plan.constraints})


#: the names :func:`evaluate` takes besides the signals' own: the CSV's column prefixes
ALIASES = {prefix: key for key, prefix in COLUMN_PREFIXES.items() if prefix != key}


def evaluate(plan: Plan, t: float | np.ndarray,
             quantities: Sequence[Quantity | str] | None = None) -> dict[str, np.ndarray]:
    """The signals ``quantities`` of :func:`trajectory_at` at ``t``, keyed by the names
    asked for: ``t``, ``s``, ``s_dot``, ``s_ddot``, ``q``, a signal (``motor_torque``, a
    :class:`Quantity`) or its CSV prefix (``tau_m``); all of them when None.  An unknown
    name is an input error before anything is computed."""
    import difflib
    tr_known = ("t", "s", "s_dot", "s_ddot", "q")
    signals = [q.value for q in Quantity if q is not Quantity.RIGID_TORQUE]
    extra = ["link_stiffness"] + (["preset"] if plan.robot.has_pairs else [])
    if not plan.robot.linear_springs:
        signals += extra
    signals += [c.name for c in plan.constraints]
    known = list(tr_known) + signals + [a for a, k in ALIASES.items() if k in signals]
    names = (list(tr_known) + signals if quantities is None else
             [q.value if isinstance(q, Quantity) else str(q) for q in quantities])
    for nm in names:
        if nm not in known:
            near = difflib.get_close_matches(nm, known, n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise InvalidInputError("quantities", f"unknown signal; {hint}known: {known}",
                                    value=nm)
    tr = trajectory_at(plan, t)
    out = {}
    for nm in names:
        key = ALIASES.get(nm, nm)
        out[nm] = getattr(tr, key) if key in tr_known else tr.signals[key]
    return out


def motor_labels(robot: Robot) -> tuple[str, ...]:
    """The column suffixes of the motor-side signals: ``1``, ``2``, ..., a pair's motors
    ``1_m1``, ``1_m2`` (:attr:`SampledTrajectory.motor_labels`)."""
    return tuple(str(j + 1) if sd == 0 else f"{j + 1}_m{1 if sd > 0 else 2}"
                 for j, sd in zip(robot.motor_joints, robot.motor_sides))


def sampled(robot: Robot, t: np.ndarray, s: np.ndarray, s_dot: np.ndarray,
            s_ddot: np.ndarray, q: np.ndarray, vals: dict[str, np.ndarray],
            meta: dict[str, object] | None = None,
            constraints: dict[str, tuple[tuple[str, ...], str]] | None = None
            ) -> SampledTrajectory:
    """A :class:`SampledTrajectory` of ``robot`` from its signals (with nonlinear springs
    the link stiffness and a pair's preset added), its motors named."""
    if not robot.linear_springs:
        vals = {**vals, **spring_signals(robot, vals[Quantity.ELASTIC_TORQUE.value], s)}
    return SampledTrajectory(t=t, s=s, s_dot=s_dot, s_ddot=s_ddot, q=q, signals=vals,
                             joint_names=tuple(robot.joint_names),
                             motor_names=tuple(robot.motor_names),
                             motor_labels=motor_labels(robot), meta=meta,
                             prismatic=robot.prismatic, constraints=constraints or {})


#: the units of the sampled signals (SI; angles in rad after the gear)
UNITS = {"t": "s", "s": "1", "s_dot": "1/s", "s_ddot": "1/s^2", "q": "rad",
         "link_velocity": "rad/s", "link_acceleration": "rad/s^2", "link_jerk": "rad/s^3",
         "link_snap": "rad/s^4", "elastic_torque": "N*m", "elastic_deflection": "rad",
         "motor_angle": "rad", "motor_velocity": "rad/s", "motor_acceleration": "rad/s^2",
         "motor_torque": "N*m", "rigid_torque": "N*m", "link_stiffness": "N*m/rad",
         "preset": "rad"}


def bounds_spec(plan: Plan) -> dict[str, dict[str, object]]:
    """The plan's bounds as plain data: quantity -> {lower, upper (per joint, or per row of
    the table), s (the table's s, None: constant)}."""
    out: dict[str, dict[str, object]] = {}
    for q in Quantity:
        b = plan.bounds.get(q) if q is not Quantity.RIGID_TORQUE else plan.bounds.rigid_torque
        if b is not None:
            out[q.value] = {"lower": np.asarray(b.lower).tolist(),
                            "upper": np.asarray(b.upper).tolist(),
                            "s": None if b.s_table is None else np.asarray(b.s_table).tolist()}
    return out


def _meta(plan: Plan) -> dict[str, object]:
    """What a sampled trajectory is of (:attr:`SampledTrajectory.meta`)."""
    robot = plan.robot
    bounds = bounds_spec(plan)
    from . import __version__
    return {"flextopp_version": __version__,
            "robot": robot.name, "joints": robot.joint_names, "motors": robot.motor_names,
            "method": plan.method.name, "status": plan.status.value,
            "duration": plan.duration, "grid": plan.grid, "solver": plan.solver,
            "springs": [sp.to_spec() for sp in robot.springs],
            "motor_inertia": robot.motor_inertia.tolist(), "bounds": bounds,
            "constrained": [q.value for q in plan.constrained],
            "constraints": [c.spec() for c in plan.constraints], "units": UNITS}


def spring_signals(robot: Robot, tau_e: np.ndarray, s: np.ndarray | None = None
                   ) -> dict[str, np.ndarray]:
    """With nonlinear springs: the link stiffness psi'(h(tau_e)) = 1 / h'(tau_e) per joint
    (``link_stiffness``, N*m/rad) and, where a joint has an antagonistic pair, its preset
    (``preset``, rad; NaN for a joint without one); a preset that follows the path is taken
    at the points s (the path coordinate of each row of tau_e)."""
    cols, pre = [], []
    for i, sp in enumerate(robot.springs):
        sched = getattr(sp, "schedule", None)
        if sched is None:
            cols.append(1.0 / sp.jet(tau_e[:, i], 1)[1])
            pre.append(np.full(tau_e.shape[0], getattr(sp, "preset", np.nan)))
            continue
        if s is None:
            raise ValueError("a scheduled preset's signals need the path coordinate")
        p = sched(np.asarray(s, dtype=float))      # psi' = 2 k a cosh(a p) cosh(a x)
        law = getattr(sp, "spring")             # (a scheduled pair's law: sinh)
        k, a = law.gain, law.rate
        x = np.arcsinh(tau_e[:, i] / (2 * k * np.cosh(a * p))) / a
        cols.append(2 * k * a * np.cosh(a * p) * np.cosh(a * x))
        pre.append(p)
    out = {"link_stiffness": np.stack(cols, axis=1)}
    if robot.has_pairs:
        out["preset"] = np.stack(pre, axis=1)
    return out
