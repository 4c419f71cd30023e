"""The plan a user gets back, as data: status, infeasibility, verification, certificate,
the sampled trajectory.  Algorithms live upstream (:mod:`flextopp.verify`,
:mod:`flextopp.trajectory`) and outputs downstream (:mod:`flextopp.io.export`); the methods
here are thin conveniences that call them."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path as FsPath
from typing import Any, Sequence

import numpy as np

from .core.constraints import Bounds, Method
from .core.quantities import Quantity
from .errors import InvalidInputError
from .model.robot import Robot
from .options import PlanOptions
from .path import EndClusteredPath
from .path.states import REST, PathState
from .transcription.quartic import PiecewiseQuartic

__all__ = ["Status", "Infeasibility", "Verification", "SampledTrajectory", "Plan", "Certificate",
           "PEAK_TOLERANCE"]

#: the default dense contract (``PlanOptions.dense_tolerance``): a plan whose dense peaks
#: exceed 1 + its tolerance of a bound of its method is flagged BOUND_EXCEEDED
PEAK_TOLERANCE = 1e-3


class Status(str, Enum):
    OPTIMAL = "optimal"                    #: solved, dense peaks within 1 + dense_tolerance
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
    s_end: float | None = None          #: end of the range of s where it fails, if a range
    s_worst: float | None = None        #: where in that range ``value`` is, if known

    @property
    def violated(self) -> bool:
        return not (self.lower <= self.value <= self.upper)

    @property
    def _of(self) -> str:
        """"joint J1" for a built-in quantity, the component's name for a constraint's."""
        builtin = self.quantity in {q.value for q in Quantity}
        return f"joint {self.joint}" if builtin else self.joint

    def __str__(self) -> str:
        if self.s_end is not None:
            worst = "" if self.s_worst is None else f"; worst at s = {self.s_worst:.4g}"
            return (f"{self.quantity} of {self._of} cannot stay within "
                    f"[{self.lower:.6g}, {self.upper:.6g}] for s in [{self.s:.4g}, "
                    f"{self.s_end:.4g}] ({self.reason}{worst})")
        where = "outside" if self.violated else "closest to (no bound violated) its bound"
        return (f"{self.quantity} of {self._of} at s = {self.s:.4g} is "
                f"{self.value:.6g}, {where} [{self.lower:.6g}, {self.upper:.6g}] "
                f"({self.reason})")


@dataclass(frozen=True)
class Verification:
    """Peaks of every bounded quantity on a dense resampling, per joint."""

    peaks: dict[str, np.ndarray]          #: quantity -> (n,) max normalised value
    where_s: dict[str, np.ndarray]        #: quantity -> (n,) s of the peak
    constrained: tuple[str, ...]
    points: int
    #: quantity -> per joint, the s-intervals where the bound is active (|x|/bound >= 0.995)
    active: dict[str, list[list[tuple[float, float]]]] = field(default_factory=dict)
    #: the contract checked: ``ok`` when every constrained peak is <= 1 + tolerance
    tolerance: float = PEAK_TOLERANCE
    #: quantity -> (n,) time of the peak (s from the plan's start)
    where_t: dict[str, np.ndarray] = field(default_factory=dict)

    def peak(self, quantity: Quantity | str) -> float:
        """The largest normalised peak of a quantity or a user constraint (by name)."""
        key = quantity.value if isinstance(quantity, Quantity) else str(quantity)
        if key not in self.peaks:
            raise InvalidInputError("quantity", f"not bounded in this plan; bounded: "
                                    f"{sorted(self.peaks)}", value=key)
        return float(np.max(self.peaks[key]))

    @property
    def worst_constrained(self) -> tuple[str, float]:
        if not self.constrained:
            return ("", 0.0)
        q = max(self.constrained, key=lambda k: float(np.max(self.peaks[k])))
        return q, float(np.max(self.peaks[q]))

    @property
    def ok(self) -> bool:
        return self.worst_constrained[1] <= 1.0 + self.tolerance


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
    #: the motors' names, one per column of the motor-side signals (the joints' own names
    #: but for a joint with an antagonistic pair: ``<joint>.m1``, ``<joint>.m2``)
    motor_names: tuple[str, ...] | None = None
    #: the column suffixes of the motor-side signals (``1``, ``2``, ...; ``1_m1``, ``1_m2``
    #: for a pair's motors)
    motor_labels: tuple[str, ...] | None = None
    #: what the samples are of (robot, method, status, T, springs, bounds, units), for the
    #: NPZ's ``metadata`` entry
    meta: dict[str, Any] | None = field(default=None, repr=False, compare=False)
    #: per joint: prismatic (its columns in m, N) or revolute (rad, N*m); empty: revolute
    prismatic: tuple[bool, ...] = ()
    #: the user and Cartesian constraints' signals: name -> (component labels, unit)
    constraints: dict[str, tuple[tuple[str, ...], str]] = field(default_factory=dict)

    def __repr__(self) -> str:
        n = self.t.size
        span = f"t = {self.t[0]:.6g} .. {self.t[-1]:.6g} s" if n else "no samples"
        return (f"SampledTrajectory({n} samples, {span}, joints {list(self.joint_names)}, "
                f"signals {sorted(self.signals)})")

    def columns(self) -> dict[str, np.ndarray]:
        """One column per signal and joint (:func:`flextopp.io.export.columns`)."""
        from .io.export import columns
        return columns(self)

    def headed_columns(self) -> dict[str, np.ndarray]:
        """The columns under names that say what they are: ``t [s]``, ``q:J1 [rad]``,
        ``theta:J1.m1 [rad]``, ... (the CSV's header, :func:`flextopp.io.export.headed_columns`)."""
        from .io.export import headed_columns
        return headed_columns(self)

    def to_dataframe(self) -> Any:
        """A pandas DataFrame (the ``batch`` extra): index ``t``, one column per signal and
        joint or motor named ``<signal>:<name>`` (``q:J1``, ``theta_dot:J1.m2``), the units
        in ``df.attrs["units"]`` and the plan's metadata in ``df.attrs["metadata"]``
        (:func:`flextopp.io.export.to_dataframe`)."""
        from .io.export import to_dataframe
        return to_dataframe(self)

    def to_csv(self, path: str | FsPath) -> None:
        """The samples as CSV, one column per signal and joint under the header of
        :meth:`headed_columns` (:func:`flextopp.io.export.write_csv`)."""
        from .io.export import write_csv
        write_csv(self, path)

    def to_npz(self, path: str | FsPath) -> None:
        from .io.export import write_npz
        write_npz(self, path)

    def to_follow_joint_trajectory_goal(self, path: str | FsPath, *, motor: bool = True,
                                        motor_suffix: str = "_motor",
                                        goal_time_tolerance: float = 0.0) -> None:
        """A ``control_msgs/action/FollowJointTrajectory`` goal in YAML
        (:func:`flextopp.io.export.write_follow_joint_trajectory_goal`)."""
        from .io.export import write_follow_joint_trajectory_goal
        write_follow_joint_trajectory_goal(self, path, motor=motor, motor_suffix=motor_suffix,
                                           goal_time_tolerance=goal_time_tolerance)

    def to_joint_trajectory_yaml(self, path: str | FsPath, *, motor: bool = True,
                                 ros1: bool = False, motor_suffix: str = "_motor",
                                 frame_id: str = "") -> None:
        """A ROS 2 ``trajectory_msgs/msg/JointTrajectory`` in YAML (ROS 1's with ``ros1``;
        :func:`flextopp.io.export.write_joint_trajectory_yaml`)."""
        from .io.export import write_joint_trajectory_yaml
        write_joint_trajectory_yaml(self, path, motor=motor, ros1=ros1,
                                    motor_suffix=motor_suffix, frame_id=frame_id)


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
    #: SCIP's last incumbent (its objective, as the live line shows it; NaN: none)
    incumbent: float = float("nan")
    #: SCIP ran on the transcription before the dense check's refinement points
    before_refinement: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {"solver": self.solver, "lower_bound": self.lower_bound, "gap": self.gap,
                "root_bound": self.root_bound, "nodes": self.nodes,
                "seconds": self.seconds, "status": self.status,
                "incumbent": None if self.incumbent != self.incumbent else self.incumbent,
                "before_refinement": self.before_refinement}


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
    #: s, estimated discretisation error of ``duration`` (second grid), None if not estimated
    duration_error: float | None = None
    #: the local solver that produced ``b``: "banded" or "ipopt" (also when IPOPT was the
    #: banded solver's fallback); "none" when no solve ran (infeasible before solving)
    solver: str = "none"
    #: the boundary states, in the coordinate of ``path.base`` (rest by default)
    start: PathState = REST
    end: PathState = REST
    #: the part [s0, s1] of the path given to :func:`flextopp.plan` that ``path.base``
    #: covers ((0, 1) but for a re-plan from a state with s > 0)
    span: tuple[float, float] = (0.0, 1.0)
    #: the dense contract of :meth:`verify` (``PlanOptions.dense_tolerance``)
    dense_tolerance: float = PEAK_TOLERANCE
    #: why ``duration_error`` is None when the second grid was tried and gave no estimate
    duration_error_note: str | None = None
    #: the user and Cartesian constraints planned with (:class:`flextopp.Constraint`)
    constraints: tuple[Any, ...] = field(default=(), repr=False)
    #: the options it was planned with (its grid's), None where unknown
    options: PlanOptions | None = field(default=None, repr=False)
    #: what a re-plan from a state of this plan starts from: the transcription it was
    #: solved on and the banded solver's final iterate (:class:`flextopp.planner.Seed`;
    #: None for other solvers and for plans the solver did not end optimal)
    seed: object | None = field(default=None, repr=False)
    #: a re-plan with a margin (:func:`flextopp.replan`): the bounds it was given, of the
    #: path given, before the margin narrowed them into :attr:`bounds`; None otherwise
    given_bounds: Bounds | None = field(default=None, repr=False)

    def column_names(self, key: str) -> list[str]:
        """The names of the columns of a bounded quantity or constraint ``key`` (joints,
        motors, or a constraint's components)."""
        for c in self.constraints:
            if c.name == key:
                return list(c.labels)
        from .core.constraints import column_names
        return column_names(self.robot, key)

    def __repr__(self) -> str:
        T = f"T = {self.duration:.6g} s" if self.b is not None else "no trajectory"
        return (f"Plan({self.method.name} on {self.robot.name}: {self.status.value}, {T}, "
                f"N = {self.grid}, solver {self.solver})")

    def __str__(self) -> str:
        return self.summary()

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
            raise InvalidInputError("plan", f"plan has no trajectory (status "
                                    f"{self.status.value})")
        u = self.b.grid.u
        bt, a1, a2, a3 = self.b.states(u)
        f1, f2 = self.path.phi(u, 1), self.path.phi(u, 2)
        s_dot = f1 * np.sqrt(np.maximum(bt, 0.0))
        s_ddot = f2 * bt + f1 * a1 / 2
        return {"u": u, "b_u": bt, "a1_u": a1, "a2_u": a2, "a3_u": a3, "s": self.path.phi(u),
                "s_dot": s_dot, "b": s_dot**2, "alpha1": 2 * s_ddot,
                "t": self.b.time_at_nodes()}

    # ------------------------------------------------------------------ evaluation

    def verify(self, resampled: Any = None) -> Verification:
        """Dense verification of this plan's b(u) (:func:`flextopp.verify.verify_plan`;
        ``resampled``: a :class:`flextopp.verify.Resampling` of this b, when already
        computed)."""
        from .verify import verify_plan
        return verify_plan(self, resampled)

    def sample(self, rate: float = 1000.0) -> SampledTrajectory:
        """The trajectory on a uniform time grid at ``rate`` Hz (last sample at T)."""
        from .trajectory import sample_plan
        return sample_plan(self, rate)

    def at_time(self, t: float | np.ndarray) -> SampledTrajectory:
        """Every signal at the times ``t`` (s; a number or an array in [0, T]), computed
        there from b(u) and fresh dynamics, not interpolated: one row per time, e.g.
        ``plan.at_time(0.3).signals["motor_angle"][0]``
        (:func:`flextopp.trajectory.trajectory_at`)."""
        from .trajectory import trajectory_at
        return trajectory_at(self, t)

    def state_at(self, t: float) -> PathState:
        """The path state (s, s_dot, s_ddot, s_dddot) at time t in [0, T], in the coordinate
        of the path given to :func:`flextopp.plan`: ``plan(..., start=plan.state_at(t))``
        continues the motion from there on the rest of that path
        (:func:`flextopp.transcription.boundary.plan_state_at`)."""
        from .transcription.boundary import SampledMotion, plan_state_at
        if self.b is None:
            raise InvalidInputError("plan", f"plan has no trajectory (status "
                                    f"{self.status.value})")
        s, sd, sdd, sddd = plan_state_at(self.b, self.path, t, self.duration)
        s0, s1 = self.span
        L = s1 - s0
        return PathState(L * sd, L * sdd, L * sddd, s0 + L * s,
                         origin=SampledMotion(self.b, self.path, self.span, self.seed))

    def evaluate(self, t: float | np.ndarray,
                 quantities: "Sequence[Quantity | str] | None" = None) -> dict[str, np.ndarray]:
        """The signals ``quantities`` at the times ``t`` (all of :meth:`at_time` by default),
        by name: ``"q"``, ``"s"``, ``"s_dot"``, ``"s_ddot"``, a quantity
        (``"motor_torque"``) or its column prefix (``"tau_m"``); one row per time
        (:func:`flextopp.trajectory.evaluate`)."""
        from .trajectory import evaluate
        return evaluate(self, t, quantities)

    def extrema(self) -> list[dict[str, Any]]:
        """Per bounded quantity and joint (or motor) its dense peak |x| / bound and where it
        is, in s and in time: rows {quantity, name, peak, s, t, constrained}
        (``pandas.DataFrame(plan.extrema())`` tabulates them)."""
        v = self.verification
        if v is None:
            raise InvalidInputError("plan", f"plan has no verification (status "
                                    f"{self.status.value})")
        rows = []
        for k, p in v.peaks.items():
            names = self.column_names(k)
            ts = v.where_t.get(k, np.full(p.shape, np.nan))
            for i, nm in enumerate(names):
                rows.append({"quantity": k, "name": nm, "peak": float(p[i]),
                             "s": float(v.where_s[k][i]), "t": float(ts[i]),
                             "constrained": k in v.constrained})
        return rows

    def _repr_html_(self) -> str:
        from .io.export import summary_html
        return summary_html(self)

    # ------------------------------------------------------------------ reporting
    def summary_dict(self) -> dict[str, Any]:
        from .io.export import summary_dict
        return summary_dict(self)

    def to_json(self, path: str | FsPath | None = None) -> str:
        from .io.export import write_json
        return write_json(self, path)

    def summary(self) -> str:
        from .io.export import summary_text
        return summary_text(self)
