"""Simulated execution of a plan on the flexible-joint robot (the paper's Table II).

Plant (Spong's reduced model, link dynamics by Pinocchio's ABA)::

    M(q) q'' + C(q, q') q' + G(q) = psi_true(theta - q)
    B_true theta'' = tau_m - psi_true(theta - q) - tau_friction(theta')

psi_true: the plant's springs (``SimulationOptions.springs``, default the plan's robot's, linear
K (theta - q) in Spong's model, :mod:`flextopp.model.springs` otherwise), every torque scaled
by 1 + ``stiffness_error``.

Controller, as on the paper's robot: the motors are position controlled, tracking the planned
motor angles with a stiff PD loop plus the planned motor torque as feed-forward::

    tau_m = tau_ff(t) + kp (theta_ref - theta) + kd (theta_dot_ref - theta_dot)

with kp = B w^2, kd = 2 zeta B w (w = 2 pi ``bandwidth_hz``), evaluated continuously with the
references sampled at ``control_rate`` and interpolated linearly, optionally saturated at
``torque_limit``.  The plant is integrated by classical RK4 with ``substeps`` steps per
sample period; signals are reported at the sample rate.  Model mismatch: viscous and Coulomb motor friction, a
relative stiffness error and a relative motor inertia error.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import InvalidInputError
from .core.quantities import Quantity
from .model.robot import Robot
from .model.pairs import AntagonisticPair
from .model.springs import Spring, check_springs
from .result import PEAK_TOLERANCE, Plan, SampledTrajectory
from .verify import normalised

logger = logging.getLogger("flextopp")

#: rad: the link counts as arrived once it stays this close to the goal
SETTLE_TOL = 1e-3

#: how a re-plan's references take over from the references in force
HANDOVERS = ("bumpless", "at_once")

__all__ = ["SimulationOptions", "SimulationResult", "simulate", "locked_motor_energy"]


@dataclass(frozen=True)
class SimulationOptions:
    """Options of :func:`simulate` (SI units)."""

    control_rate: float = 1000.0      #: Hz, controller period and feed-forward hold
    substeps: int = 10                #: RK4 steps per control period
    bandwidth_hz: float = 30.0        #: PD loop natural frequency on the motor inertia
    damping_ratio: float = 1.0
    settle: float = 0.3               #: s simulated after the planned end
    viscous_friction: float = 0.0     #: N*m*s/rad on each motor
    coulomb_friction: float = 0.0     #: N*m on each motor (smoothed over 1e-3 rad/s)
    stiffness_error: float = 0.0      #: relative: K_true = K (1 + e)
    inertia_error: float = 0.0        #: relative: B_true = B (1 + e)
    torque_limit: np.ndarray | float | None = None   #: motor torque saturation, N*m
    lock_motors: bool = False         #: hold theta fixed (for energy checks)
    initial_link_offset: np.ndarray | float = 0.0    #: rad added to the initial link angles
    #: the plant's springs, one per joint (None: the plan's robot's), e.g. the nonlinear
    #: actuator a plan made for linear springs runs on
    springs: tuple[Spring, ...] | None = None
    #: Hz: re-plan the rest of the motion from the measured state this often
    #: (:func:`flextopp.replan`; None: the plan runs open loop)
    replan_rate: float | None = None
    #: the re-plan's projection of the measured state (:data:`flextopp.replanning.REPLAN_TOLERANCE`)
    replan_tolerance: float = 0.05
    #: the fraction of the motor torque and velocity bounds each re-plan keeps free for the
    #: PD loop (:func:`flextopp.replan`'s ``margin``; a number, or one per quantity)
    replan_margin: float | dict[str, float] = 0.0
    #: how a re-plan's references take over: "bumpless" (offset to start where the
    #: references in force are, :class:`_Bumpless`) or "at_once" (they step)
    replan_handover: str = "bumpless"
    #: s: each re-plan takes over this long after the state it starts from was measured
    #: (a real loop's computing time): it is planned from that state predicted over the
    #: latency along the references in force, and the plant runs on them meanwhile; 0: at
    #: once (the latency then reported, not simulated).  Below one re-plan period.
    replan_latency: float = 0.0

    def _margins(self) -> tuple[tuple[str, Any], ...]:
        m = self.replan_margin
        return tuple(m.items()) if isinstance(m, dict) else (("", m),)

    @property
    def keeps_margin(self) -> bool:
        """Whether the re-plans keep a margin (any of ``replan_margin`` above 0)."""
        return any(v > 0 for _, v in self._margins())

    @property
    def replan_steps(self) -> int:
        """Control periods between two re-plans (``replan_rate`` given)."""
        assert self.replan_rate is not None
        return max(1, int(round(self.control_rate / self.replan_rate)))

    @property
    def latency_steps(self) -> int:
        """Control periods of ``replan_latency``, rounded up (0: none)."""
        return int(np.ceil(self.replan_latency * self.control_rate - 1e-9))

    def validated(self) -> "SimulationOptions":
        for name in ("control_rate", "bandwidth_hz", "damping_ratio"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise InvalidInputError(f"simulation.{name}", "must be positive", value=v)
        if self.substeps < 1:
            raise InvalidInputError("simulation.substeps", "must be >= 1", value=self.substeps)
        for name in ("viscous_friction", "coulomb_friction", "settle"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise InvalidInputError(f"simulation.{name}", "must be >= 0", value=v)
        if self.replan_rate is not None and not (np.isfinite(self.replan_rate)
                                                 and 0 < self.replan_rate <= self.control_rate):
            raise InvalidInputError("simulation.replan_rate", "must be a positive rate up "
                                    "to the control rate (Hz)", value=self.replan_rate)
        for key, v in self._margins():
            if not (isinstance(v, (int, float)) and np.isfinite(v) and 0 <= v < 0.5):
                raise InvalidInputError("simulation.replan_margin" + (f".{key}" if key else ""),
                                        "must be a fraction in [0, 0.5) of the bound's width",
                                        value=v)
        if self.replan_rate is None and self.keeps_margin:
            raise InvalidInputError("simulation.replan_margin", "a margin is what re-plans "
                                    "keep: give a re-plan rate too (replan_rate, --replan)",
                                    value=self.replan_margin)
        if not (np.isfinite(self.replan_latency) and self.replan_latency >= 0):
            raise InvalidInputError("simulation.replan_latency", "must be >= 0 (s)",
                                    value=self.replan_latency)
        if self.replan_latency > 0 and self.replan_rate is None:
            raise InvalidInputError("simulation.replan_latency", "a latency is a re-plan's: "
                                    "give a re-plan rate too (replan_rate, --replan)",
                                    value=self.replan_latency)
        if self.replan_rate is not None and self.latency_steps >= self.replan_steps:
            chunk = self.replan_steps
            raise InvalidInputError("simulation.replan_latency", f"must be below one re-plan "
                                    f"period, {chunk} control periods ({chunk:d} / "
                                    f"{self.control_rate:g} Hz), rounded up to whole control "
                                    f"periods", value=self.replan_latency)
        if self.replan_handover not in HANDOVERS:
            raise InvalidInputError("simulation.replan_handover", f"expected one of "
                                    f"{list(HANDOVERS)}", value=self.replan_handover)
        if not (np.isfinite(self.replan_tolerance) and 0 < self.replan_tolerance < 1):
            raise InvalidInputError("simulation.replan_tolerance", "must be in (0, 1)",
                                    value=self.replan_tolerance)
        for name in ("stiffness_error", "inertia_error"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= -1:
                raise InvalidInputError(f"simulation.{name}", "relative error must be > -1",
                                        value=v)
        return self


@dataclass(frozen=True)
class SimulationResult:
    """Executed signals at the control rate; arrays (len(t), n)."""

    t: np.ndarray
    signals: dict[str, np.ndarray]            #: q, link_velocity, motor_angle, ...
    planned_duration: float
    duration: float                           #: time when the link settles (NaN: never)
    stiffness: np.ndarray                     #: the plant's (true) K at rest
    settled: bool = True                      #: within SETTLE_TOL of the goal at the end
    peaks: dict[str, float] = field(default_factory=dict)   #: executed max |x|/bound
    tracking_error: float = float("nan")      #: max |q_exec - q_plan| over the motion, rad
    #: the plan's bounded quantities among ``peaks`` and its dense contract: ``exceeded``
    #: lists the executed peaks above 1 + tolerance of a bound the plan was made to hold
    constrained: tuple[str, ...] = ()
    tolerance: float = PEAK_TOLERANCE
    springs: tuple[Spring, ...] = ()          #: the plant's springs
    #: the joint of each motor column of the motor-side signals (the plant's motors)
    motor_joints: np.ndarray | None = None
    #: with re-planning: each re-plan's wall time (s), and how many of them failed (the
    #: motion then went on with the plan before)
    replan_seconds: tuple[float, ...] = ()
    replan_failures: int = 0
    #: the simulated latency (s: ``SimulationOptions.replan_latency`` rounded up to whole
    #: control periods), and how many re-plans during the motion took longer than it on
    #: this machine (in a real loop: late; not the one at t = 0 that a margin adds)
    replan_latency: float = 0.0
    replan_late: int = 0

    @property
    def exceeded(self) -> dict[str, float]:
        return {k: v for k, v in self.peaks.items()
                if k in self.constrained and v > 1.0 + self.tolerance}

    def summary(self) -> str:
        T = (f"T = {self.duration:.4f} s" if self.settled else
             f"not settled within {SETTLE_TOL:g} rad by t = {self.t[-1]:.3f} s")
        lines = [f"executed: {T} (planned {self.planned_duration:.4f} s), "
                 f"max link tracking error {self.tracking_error:.3g} rad"]
        if self.replan_seconds or self.replan_failures:
            ms = np.array(self.replan_seconds) * 1e3
            lat = (f", latency median {np.median(ms):.1f} ms, p99 {np.percentile(ms, 99):.1f} "
                   f"ms" if ms.size else "")
            lines.append(f"{ms.size} re-plans{lat}"
                         + (f"; {self.replan_failures} of them failed (the plan before "
                            "went on)" if self.replan_failures else "")
                         + (f"; those during the motion taking over "
                            f"{1e3 * self.replan_latency:g} ms after their measurement, "
                            f"{self.replan_late} of them computed slower than that here"
                            if self.replan_latency else ""))
        over = self.exceeded
        for k, v in self.peaks.items():
            flag = f"  > 1 + {self.tolerance:g}: exceeds its bound" if k in over else ""
            lines.append(f"   {k:<20s} executed peak |x|/bound {v:8.3f}{flag}")
        return "\n".join(lines)


@dataclass(frozen=True)
class _Plant:
    """The true elastic robot: link dynamics (Pinocchio ABA) driven by the springs, motors
    with inertia B, friction; state x = (q, q_dot, theta, theta_dot), theta one per motor
    (a joint with an antagonistic pair has two, each with its own spring phi(theta_i - q)
    on the link)."""

    model: Any
    data: Any
    springs: tuple[Spring, ...]
    B: np.ndarray                 #: per motor
    opts: SimulationOptions
    joints: np.ndarray            #: the joint of each motor

    @property
    def n(self) -> int:
        return len(self.springs)

    @property
    def m(self) -> int:
        return int(self.joints.size)

    def motor_torques(self, x: np.ndarray) -> np.ndarray:
        """Each motor's spring torque at x = theta_motor - q_joint (one row or (samples, m)):
        psi of its joint's spring, or phi of a pair's own springs."""
        laws = tuple(sp.spring if isinstance(sp, AntagonisticPair) else sp
                     for sp in (self.springs[j] for j in self.joints))
        if all(s.is_linear for s in laws):
            return np.array([s.rest_stiffness for s in laws]) * x
        return _spring_torques(laws, x)

    def link_torques(self, sigma: np.ndarray) -> np.ndarray:
        """The elastic torque on each link: the sum of its motors' spring torques."""
        if self.m == self.n:
            return sigma
        out = np.zeros(sigma.shape[:-1] + (self.n,))
        for c, j in enumerate(self.joints):
            out[..., j] += sigma[..., c]
        return out

    def friction(self, thd: np.ndarray) -> np.ndarray:
        o = self.opts
        return o.viscous_friction * thd + o.coulomb_friction * np.tanh(thd / 1e-3)

    def rhs(self, x: np.ndarray, tau_m: np.ndarray) -> np.ndarray:
        n, m = self.n, self.m
        q, qd = x[:n], x[n:2 * n]
        th, thd = x[2 * n:2 * n + m], x[2 * n + m:]
        sigma = self.motor_torques(th - q[self.joints])
        tau_e = self.link_torques(sigma)
        qdd = pin.aba(self.model, self.data, q, qd, tau_e)
        locked = self.opts.lock_motors
        thdd = np.zeros(m) if locked else (tau_m - sigma - self.friction(thd)) / self.B
        return np.concatenate([qd, qdd, np.zeros(m) if locked else thd, thdd])


@dataclass(frozen=True)
class _Controller:
    """PD on the motor angles + torque feed-forward; references (theta, theta_dot, tau_ff)
    linearly interpolated between their samples, the rest state at the goal after the end."""

    t_ref: np.ndarray
    R: np.ndarray                 #: rows (theta, theta_dot, tau_ff) at t_ref
    kp: np.ndarray
    kd: np.ndarray
    limit: np.ndarray | None

    def reference(self, tt: float) -> np.ndarray:
        """(theta, theta_dot, tau_ff) at the controller's time tt, one row of 3 m."""
        t_ref, R = self.t_ref, self.R
        j = min(int(np.searchsorted(t_ref, tt, side="right")) - 1, len(t_ref) - 2)
        w_ = (tt - t_ref[j]) / (t_ref[j + 1] - t_ref[j])
        return (1 - w_) * R[j] + w_ * R[j + 1]

    def __call__(self, tt: float, x: np.ndarray) -> np.ndarray:
        return _pd(self, self.reference(tt), x)


def _pd(c: "_Controller | _Bumpless", r: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The motor torques of the PD loop with feed-forward on the reference row r."""
    m = c.kp.size                     # motors; the state's motor part is its last 2 m
    th, thd = x[-2 * m:-m], x[-m:]
    tau = r[2 * m:] + c.kp * (r[:m] - th) + c.kd * (r[m:2 * m] - thd)
    return tau if c.limit is None else np.clip(tau, -c.limit, c.limit)


#: s: the time constant over which a bumpless hand-over's velocity offset fades
HANDOVER_VELOCITY_TIME = 0.02
#: s: after the planned end, the time over which its offsets go (a cubic Hermite)
HANDOVER_END_TIME = 0.1


@dataclass(frozen=True)
class _Bumpless:
    """A re-plan's references taking over from the references in force without a step
    (``SimulationOptions.replan_handover = "bumpless"``): the new motor angles and velocities
    plus the offsets e0, v0 that make them start where the references in force are at the
    hand-over. The velocity offset fades with the time constant HANDOVER_VELOCITY_TIME (its
    integral is added to the angle, so the two stay consistent); the angle offset is held
    to the new plan's end (a re-plan starts from the path point of a measured link that lies
    off the path by the model's error: putting it back at once would ask the motors for a
    step), then both go to zero over HANDOVER_END_TIME at rest (a cubic Hermite: angle and
    velocity continuous). The feed-forward is the new plan's."""

    new: _Controller
    e0: np.ndarray
    v0: np.ndarray
    t_end: float                  #: s, the new plan's duration

    @property
    def kp(self) -> np.ndarray:
        return self.new.kp

    @property
    def kd(self) -> np.ndarray:
        return self.new.kd

    @property
    def limit(self) -> np.ndarray | None:
        return self.new.limit

    def offset(self, tt: float) -> tuple[np.ndarray, np.ndarray]:
        """The angle and velocity offsets at the new controller's time tt."""
        tau = HANDOVER_VELOCITY_TIME
        t = min(max(tt, 0.0), self.t_end)
        g = np.exp(-t / tau)
        e, v = self.e0 + self.v0 * tau * (1.0 - g), self.v0 * g
        if tt <= self.t_end:
            return e, v
        # (a cubic Hermite from the offsets at the end to zero: angle and velocity
        # continuous there)
        T = HANDOVER_END_TIME
        x = min((tt - self.t_end) / T, 1.0)
        h00, h10 = 2 * x ** 3 - 3 * x ** 2 + 1, x ** 3 - 2 * x ** 2 + x
        d00, d10 = 6 * x ** 2 - 6 * x, 3 * x ** 2 - 4 * x + 1
        return e * h00 + T * v * h10, (e * d00 + T * v * d10) / T

    def reference(self, tt: float) -> np.ndarray:
        r = self.new.reference(tt).copy()
        m = self.kp.size
        e, v = self.offset(tt)
        r[:m] += e
        r[m:2 * m] += v
        return r

    def __call__(self, tt: float, x: np.ndarray) -> np.ndarray:
        return _pd(self, self.reference(tt), x)


def _motor_references(robot: Robot, springs: tuple[Spring, ...], theta: np.ndarray,
                      theta_dot: np.ndarray, tau: np.ndarray, theta_ddot: np.ndarray,
                      q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plan's motor references (columns of the plan's robot) as the plant's motors:
    the same motors, or for a joint the plan drives with one motor and the plant with an
    antagonistic pair, the pair's motors at theta +- p (its preset; how a pair is commanded,
    by its equilibrium position and preset) with the planned velocity, each with the torque
    its own spring and inertia need along the planned motion, B theta'' + phi(theta - q +- p);
    and the plant's motor joints."""
    joints = np.array([j for j, sp in enumerate(springs) for _ in range(sp.motors)],
                      dtype=np.int64)
    cols_th, cols_v, cols_t = [], [], []
    c = 0
    for j, sp in enumerate(springs):
        have = robot.springs[j].motors
        if have == sp.motors:
            for k in range(have):
                cols_th.append(theta[..., c + k]); cols_v.append(theta_dot[..., c + k])
                cols_t.append(tau[..., c + k])
        elif have == 1 and isinstance(sp, AntagonisticPair):
            x = theta[..., c] - q[..., j]
            for side in (1, -1):
                cols_th.append(theta[..., c] + sp.offset(side))
                cols_v.append(theta_dot[..., c])
                cols_t.append(robot.motor_inertia[j] * theta_ddot[..., c]
                              + sp.motor_torque(x, side))
        else:
            raise InvalidInputError("simulation.springs", "the plant's actuator has fewer "
                                    "motors than the plan drives (a plan for an antagonistic "
                                    "pair runs on a pair)", joint=robot.joint_names[j],
                                    value=sp.describe())
        c += have
    return (np.stack(cols_th, axis=-1), np.stack(cols_v, axis=-1), np.stack(cols_t, axis=-1),
            joints)


def _controller(plan: Plan, ref: SampledTrajectory, opts: SimulationOptions,
                plant: _Plant) -> _Controller:
    robot = plan.robot
    w = 2 * np.pi * opts.bandwidth_hz
    # after the planned end the references are the rest state at the goal: motor angle
    # q_end + h(g(q_end)) (K^-1 g(q_end) for linear springs), zero velocity, feed-forward
    # the static gravity torque (a pair's motors at +- p about it, each holding its own
    # spring's torque)
    tau_rest = robot.static_elastic_torque(ref.q[-1][None, :])[0]
    # the springs at the goal: a preset that follows the path is held at its value there
    at_end = [sp.at_preset(float(sp.preset_at(np.array([1.0]))[0]))
              if isinstance(sp, AntagonisticPair) and sp.schedule is not None else sp
              for sp in robot.springs]
    x_rest = (tau_rest / robot.stiffness if robot.linear_springs else
              np.array([s.inverse(np.array([t]))[0] for s, t in zip(at_end, tau_rest)]))
    cols, sides = robot.motor_joints, robot.motor_sides
    pairs = [at_end[j] for j in cols]
    off = np.array([sp.offset(int(sd)) if isinstance(sp, AntagonisticPair) else 0.0
                    for sp, sd in zip(pairs, sides)])
    th_rest = (ref.q[-1] + x_rest)[cols] + off
    ff_rest = np.array([float(sp.motor_torque(np.array(x_rest[j]), int(sd)))
                        if isinstance(sp, AntagonisticPair) else tau_rest[j]
                        for sp, j, sd in zip(pairs, cols, sides)])
    t_ref = np.concatenate([ref.t, [ref.t[-1] + 1e-9, ref.t[-1] + 10 * (plan.duration + 1)]])
    sig = ref.signals
    th = np.vstack([sig[Quantity.MOTOR_ANGLE.value], th_rest[None, :], th_rest[None, :]])
    thd = np.vstack([sig[Quantity.MOTOR_VELOCITY.value], np.zeros((2, cols.size))])
    ff = np.vstack([sig[Quantity.MOTOR_TORQUE.value], ff_rest[None, :], ff_rest[None, :]])
    thdd = np.vstack([sig[Quantity.MOTOR_ACCELERATION.value], np.zeros((2, cols.size))])
    q = np.vstack([ref.q, ref.q[-1:], ref.q[-1:]])
    th, thd, ff, joints = _motor_references(robot, plant.springs, th, thd, ff, thdd, q)
    lim = None if opts.torque_limit is None else np.broadcast_to(
        np.asarray(opts.torque_limit, float), (plant.n,))[joints]
    B = robot.motor_inertia[joints]              # the controller's (nominal) B
    return _Controller(t_ref=t_ref, R=np.hstack([th, thd, ff]), kp=B * w**2,
                       kd=2 * opts.damping_ratio * B * w, limit=lim)


def _integrate(plant: _Plant, control: "_Controller | _Bumpless", x: np.ndarray, steps: int,
               opts: SimulationOptions, k0: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Classical RK4 with ``opts.substeps`` sub-steps per control period; the states and the
    applied motor torques at the control instants (the controller's time from control step
    ``k0``: each instant's time computed from its step's number, so that a run in pieces
    integrates what one run does, to the last bit)."""
    dt = 1.0 / opts.control_rate
    h = dt / opts.substeps

    def f(tt: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tau = control(tt, x)
        return plant.rhs(x, tau), tau

    X = np.empty((steps + 1, x.size))
    TAU = np.empty((steps + 1, plant.m))
    X[0] = x
    for k in range(steps):
        for m in range(opts.substeps):
            tt = (k0 + k) * dt + m * h
            k1, tau = f(tt, x)
            if m == 0:
                TAU[k] = tau
            k2 = f(tt + h / 2, x + 0.5 * h * k1)[0]
            k3 = f(tt + h / 2, x + 0.5 * h * k2)[0]
            k4 = f(tt + h, x + h * k3)[0]
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        X[k + 1] = x
    TAU[-1] = control((k0 + steps) * dt, x)
    return X, TAU


@dataclass
class _Executed:
    """The executed states and torques at the control instants, and what they were planned
    to be: the references of the plans in force, spliced in time (t, s, q)."""

    X: np.ndarray
    TAU: np.ndarray
    t_ref: np.ndarray
    s_ref: np.ndarray
    q_ref: np.ndarray
    planned_end: float                #: s, when the last plan in force ends
    seconds: tuple[float, ...] = ()
    failures: int = 0
    late: int = 0


def _predicted(state: np.ndarray, control: "_Controller | _Bumpless", ref: SampledTrajectory,
               tt: float, lag: float, n: int, m: int) -> np.ndarray:
    """The measured plant state (q, q_dot, theta, theta_dot) carried ``lag`` s ahead along
    the plan in force, whose references are at its time tt: the link's by the plan's own
    motion, the motors' by the controller's references (with a bumpless hand-over's
    offsets), so that a deviation measured now is kept (a re-plan starts from where the
    robot will be when it takes over)."""
    q_d = [np.array([np.interp(t, ref.t, ref.q[:, j]) for j in range(n)]) for t in (tt, tt + lag)]
    lv = ref.signals[Quantity.LINK_VELOCITY.value]
    v_d = [np.array([np.interp(t, ref.t, lv[:, j]) for j in range(n)]) for t in (tt, tt + lag)]
    r0, r1 = control.reference(tt), control.reference(tt + lag)
    return state + np.concatenate([q_d[1] - q_d[0], v_d[1] - v_d[0],
                                   r1[:m] - r0[:m], r1[m:2 * m] - r0[m:2 * m]])


def _replanned(plan: Plan, ref: SampledTrajectory, plant: _Plant, x: np.ndarray,
               opts: SimulationOptions) -> _Executed:
    """Run the plan, re-planning the rest of the motion from the measured state every
    1 / replan_rate s (:func:`flextopp.replanning.replan`) while more than two re-plan periods
    of it are left (with a margin, first at t = 0: the loop's own plan keeps it from the
    start); each new plan's references take over at once or bumpless
    (``replan_handover``), its latency reported; with ``replan_latency`` simulated too:
    a re-plan is planned from the measured state predicted over the latency
    (:func:`_predicted`) and takes over that long after the measurement, the plant running on
    the references in force meanwhile."""
    from .replanning import replan
    from .path.states import RobotState
    dt = 1.0 / opts.control_rate
    assert opts.replan_rate is not None
    chunk = opts.replan_steps
    n, m = plant.n, plant.m
    cur, cur_ref, since = plan, ref, 0       # the plan in force, from control step `since`
    control: _Controller | _Bumpless = _controller(cur, cur_ref, opts, plant)
    old_since = 0
    Xs: list[np.ndarray] = [x[None, :]]
    TAUs: list[np.ndarray] = []
    pieces: list[tuple[SampledTrajectory, int, int | None]] = []
    seconds: list[float] = []
    failures = late = k = lag = 0
    n_lat = opts.latency_steps
    margin = opts.replan_margin
    if opts.keeps_margin:
        # the loop's own first plan: the plan's motion with the margin kept from its start
        t_wall = time.perf_counter()
        try:
            first: Plan | None = replan(plan, plan.state_at(0.0), margin=margin)
        except Exception as exc:     # (as any re-plan: the plan given goes on)
            logger.info("re-plan at t = 0 failed: %s: %s", type(exc).__name__, exc)
            first = None
        seconds.append(time.perf_counter() - t_wall)
        if first is None or first.b is None or first.status.value != "optimal":
            failures += 1
        else:
            cur, cur_ref = first, first.sample(opts.control_rate)
            control = _controller(cur, cur_ref, opts, plant)
    while True:
        left = since * dt + cur.duration - k * dt      # planned time left
        active = left > 2.0 / opts.replan_rate
        # (a re-plan's latency was spent of this period already)
        count = chunk - lag if active else int(np.ceil((left + opts.settle) / dt))
        lag = 0
        X, TAU = _integrate(plant, control, x, count, opts, k0=k - since)
        Xs.append(X[1:]); TAUs.append(TAU[:-1])
        x, k = X[-1], k + count
        if not active or since * dt + cur.duration - k * dt <= 2.0 / opts.replan_rate:
            if active:                       # too little left to re-plan: run it out
                left = since * dt + cur.duration - k * dt
                X, TAU = _integrate(plant, control, x, int(np.ceil((left + opts.settle) / dt)),
                                    opts, k0=k - since)
                Xs.append(X[1:]); TAUs.append(TAU[:-1])
                x, k = X[-1], k + X.shape[0] - 1
            break
        xs = x if not n_lat else _predicted(x, control, cur_ref, (k - since) * dt,
                                            n_lat * dt, n, m)
        state = RobotState(q=xs[:n], q_dot=xs[n:2 * n], theta=xs[2 * n:2 * n + m],
                           theta_dot=xs[2 * n + m:])
        t_wall = time.perf_counter()
        try:
            new = replan(cur, state, tolerance=opts.replan_tolerance,
                         margin=opts.replan_margin)
        except Exception as exc:     # any failure of one re-plan: the plan before goes on
            logger.info("re-plan at t = %.4f s failed: %s: %s", k * dt, type(exc).__name__, exc)
            new = None
        seconds.append(time.perf_counter() - t_wall)
        if n_lat:
            # the latency: the plant runs on the references in force until the re-plan
            # takes over (or, failed, the next measurement comes a period after this one)
            late += seconds[-1] > n_lat * dt
            X, TAU = _integrate(plant, control, x, n_lat, opts, k0=k - since)
            Xs.append(X[1:]); TAUs.append(TAU[:-1])
            x, k, lag = X[-1], k + n_lat, n_lat
        if new is None or new.b is None or new.status.value != "optimal":
            failures += 1
            continue
        pieces.append((cur_ref, since, k))
        old_since = since
        cur, since = new, k
        cur_ref = cur.sample(opts.control_rate)
        fresh = _controller(cur, cur_ref, opts, plant)
        if opts.replan_handover == "bumpless":
            r_old, r_new = control.reference((k - old_since) * dt), fresh.reference(0.0)
            control = _Bumpless(fresh, r_old[:m] - r_new[:m], r_old[m:2 * m] - r_new[m:2 * m],
                                cur.duration)
        else:
            control = fresh
    pieces.append((cur_ref, since, None))
    t_ref, s_ref, q_ref = [], [], []
    for r, a, e in pieces:                      # each plan's samples while it was in force
        keep = r.t < ((e - a) * dt if e is not None else np.inf) - 1e-12
        t_ref.append(a * dt + r.t[keep]); s_ref.append(r.s[keep]); q_ref.append(r.q[keep])
    X_all = np.concatenate(Xs)
    TAU_all = np.concatenate(TAUs + [control((k - since) * dt, x)[None, :]])
    return _Executed(X_all, TAU_all, np.concatenate(t_ref), np.concatenate(s_ref),
                     np.concatenate(q_ref), since * dt + cur.duration, tuple(seconds), failures,
                     late)


def simulate(plan: Plan, options: SimulationOptions | None = None) -> SimulationResult:
    """Execute ``plan`` on the simulated elastic robot: plant, controller, integration, then
    the executed signals, settling time, tracking error and peaks."""
    opts = (options or SimulationOptions()).validated()
    if plan.b is None:
        raise InvalidInputError("plan", "plan has no trajectory", value=plan.status.value)
    if not plan.end.is_rest:
        raise InvalidInputError("plan.end", "the simulation runs a plan to rest and holds its "
                                "goal; a plan that ends in motion hands over to another one",
                                value=plan.end.derivatives())
    robot = plan.robot
    n = robot.n
    springs = robot.springs if opts.springs is None else check_springs(opts.springs,
                                                                        robot.joint_names)
    if opts.stiffness_error:
        springs = tuple(s.scaled(1 + opts.stiffness_error) for s in springs)
    K = np.array([s.rest_stiffness for s in springs])
    ref = plan.sample(opts.control_rate)
    sig0 = ref.signals
    th0, thd0, _, joints = _motor_references(
        robot, springs, sig0[Quantity.MOTOR_ANGLE.value][0],
        sig0[Quantity.MOTOR_VELOCITY.value][0], sig0[Quantity.MOTOR_TORQUE.value][0],
        sig0[Quantity.MOTOR_ACCELERATION.value][0], ref.q[0])
    plant = _Plant(model=robot.model, data=robot.model.createData(), springs=springs,
                   B=robot.motor_inertia[joints] * (1 + opts.inertia_error), opts=opts,
                   joints=joints)
    dt = 1.0 / opts.control_rate
    q_init = ref.q[0] + np.broadcast_to(np.asarray(opts.initial_link_offset, float), (n,))
    # the robot starts in the plan's start state (rest, or a start in motion)
    qd0 = sig0[Quantity.LINK_VELOCITY.value][0]
    x0 = np.concatenate([q_init, qd0, th0, thd0])
    if opts.replan_rate is None:
        steps = int(np.ceil((plan.duration + opts.settle) / dt))
        X, TAU = _integrate(plant, _controller(plan, ref, opts, plant), x0, steps, opts)
        ex = _Executed(X, TAU, ref.t, ref.s, ref.q, plan.duration)
    else:
        if robot.scheduled:
            raise InvalidInputError("simulation.replan_rate", "re-planning a robot whose "
                                    "preset changes along the path: not yet",
                                    value=opts.replan_rate)
        if int(joints.size) != len(robot.motor_names):
            raise InvalidInputError("simulation.replan_rate", "re-planning needs the plant's "
                                    "motors to be the plan's (a measured state per motor)",
                                    value=opts.replan_rate)
        ex = _replanned(plan, ref, plant, x0, opts)
        X, TAU = ex.X, ex.TAU
        steps = X.shape[0] - 1
    t = np.arange(steps + 1) * dt
    m = plant.m
    q, qd = X[:, :n], X[:, n:2 * n]
    th, thd = X[:, 2 * n:2 * n + m], X[:, 2 * n + m:]
    x_motor = th - q[:, joints]
    tau_e = plant.link_torques(plant.motor_torques(x_motor))
    sig = {"q": q, Quantity.LINK_VELOCITY.value: qd, Quantity.MOTOR_ANGLE.value: th,
           Quantity.MOTOR_VELOCITY.value: thd, Quantity.MOTOR_TORQUE.value: TAU,
           Quantity.ELASTIC_TORQUE.value: tau_e, Quantity.ELASTIC_DEFLECTION.value: -x_motor}
    # executed duration: the planned one, or later if the link is still outside a band of
    # SETTLE_TOL rad around the goal after it
    err_goal = np.abs(q - ref.q[-1]).max(axis=1)
    outside = np.flatnonzero(err_goal > SETTLE_TOL)
    settled = not (outside.size and outside[-1] == steps)
    duration = max(ex.planned_end, float(t[min(outside[-1] + 1, steps)]) if outside.size
                   else 0.0) if settled else float("nan")
    during = t <= ex.t_ref[-1] + 1e-12                    # the planned motion's instants
    q_plan = np.stack([np.interp(t[during], ex.t_ref, ex.q_ref[:, j]) for j in range(n)],
                      axis=1)
    track = float(np.abs(q[during] - q_plan).max())
    peaks = {}
    s_of_t = np.clip(np.interp(t, ex.t_ref, ex.s_ref, right=1.0), 0, 1)   # planned s
    for key in (Quantity.MOTOR_ANGLE, Quantity.MOTOR_VELOCITY, Quantity.MOTOR_TORQUE,
                Quantity.ELASTIC_DEFLECTION):
        bound = plan.bounds.get(key)
        if bound is None:
            continue
        lo, hi = bound.at(s_of_t)
        if sig[key.value].shape[1] != n:         # a bound per joint holds for its motors
            lo, hi = lo[:, joints], hi[:, joints]
        peaks[key.value] = float(normalised(sig[key.value], lo, hi).max())
    return SimulationResult(t=t, signals=sig, planned_duration=ex.planned_end,
                            duration=duration, stiffness=K, settled=settled, peaks=peaks,
                            tracking_error=track,
                            constrained=tuple(q.value for q in plan.constrained),
                            tolerance=plan.dense_tolerance, springs=springs,
                            motor_joints=joints, replan_seconds=ex.seconds,
                            replan_failures=ex.failures,
                            replan_latency=opts.latency_steps * dt if ex.seconds else 0.0,
                            replan_late=ex.late)


def locked_motor_energy(plan: Plan, result: SimulationResult) -> np.ndarray:
    """Link kinetic + gravity potential + spring energy along a simulation (for checks with
    ``lock_motors=True`` and no friction: it is conserved)."""
    robot = plan.robot
    model, data = robot.model, robot.model.createData()
    q = result.signals["q"]
    qd = result.signals[Quantity.LINK_VELOCITY.value]
    th = result.signals[Quantity.MOTOR_ANGLE.value]
    springs = result.springs
    # per motor its spring's law and joint (a pair: each of its two springs)
    laws = [(sp.spring if isinstance(sp, AntagonisticPair) else sp, j)
            for j, sp in enumerate(springs) for _ in range(sp.motors)]
    E = np.empty(len(result.t))
    for k in range(len(result.t)):
        M = pin.crba(model, data, q[k])
        pot = pin.computePotentialEnergy(model, data, q[k])
        spring = sum(law.energy(np.array([th[k, c] - q[k, j]]))[0]
                     for c, (law, j) in enumerate(laws))
        E[k] = 0.5 * qd[k] @ M @ qd[k] + pot + spring
    return E


def _spring_torques(springs: tuple[Spring, ...], x: np.ndarray) -> np.ndarray:
    """psi_i(x[..., i]) per joint."""
    out = np.empty_like(x, dtype=float)
    for i, s in enumerate(springs):
        out[..., i] = s.psi(x[..., i])
    return out
