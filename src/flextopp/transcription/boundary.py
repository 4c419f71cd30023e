"""Boundary states in motion: their equality rows, their check before solving, the state of
a plan at a time, and the path state a measured robot state implies (docs/method.md §11).

On the re-timed path s = phi(u) with b~ = u_dot^2 (a1..a3 its u-derivatives):

    s_dot   = phi' sqrt(b~)
    s_ddot  = phi'' b~ + phi' a1 / 2
    s_dddot = sqrt(b~) (phi''' b~ + (3/2) phi'' a1 + phi' a2 / 2)

An end in motion has contact order 1 (phi' != 0 there).  Its state fixes b~ by the first
line, then a1 by the second and a2 by the third (divided by sqrt(b~) = s_dot / phi', a
constant): every row is *linear* in (b~, a1, a2), a canonical row with equal bounds at the
end point and none elsewhere, so every solver gets it without change.  How many rows: the
time derivatives below the highest order p the bounds involve (the same that rest fixes):
s_dot always, s_ddot from p = 3 (jerk), s_dddot from p = 4 (snap, motor torque).
"""

from __future__ import annotations

from dataclasses import replace, dataclass

import numpy as np

from ..core.constraints import CanonicalConstraint
from ..core.dynamics import project_dynamics
from ..core.monomials import FACTORS, INDEX, MONOMIALS
from ..core.quantities import LinearForm, Quantity
from ..errors import InvalidInputError
from ..model.robot import Robot
from ..path import EndClusteredPath, Path
from ..path.states import PathState, RobotState, SubPath
from .quartic import PiecewiseQuartic

__all__ = ["fixed_count", "retimed_state", "boundary_rows", "state_on_retimed",
           "path_state_from_robot", "free_state_intervals", "END_NAMES",
           "end_state_violation", "admit_boundary", "plan_state_at", "BOUNDARY_TOLERANCE",
           "Ends", "resolve_boundary", "PARENT_S_TOLERANCE",
           "SampledMotion"]

#: which end: the row label and where it is on the re-timed path
END_NAMES = {"start": 0.0, "end": 1.0}


def fixed_count(order: int) -> int:
    """Time derivatives of s a state in motion fixes for bounds of highest order p."""
    return min(3, max(1, order - 1))


def retimed_state(path: EndClusteredPath, which: str, state: PathState
                  ) -> tuple[float, float, float]:
    """(b~, a1, a2) at the end ``which`` of the re-timed path for the state (the inverse of
    the three relations of the module docstring)."""
    u = np.array([END_NAMES[which]])
    f1, f2, f3 = (float(path.phi(u, k)[0]) for k in (1, 2, 3))
    sd, sdd, sddd = state.derivatives()
    b = (sd / f1) ** 2
    a1 = 2.0 * (sdd - f2 * b) / f1
    a2 = 2.0 * (sddd / np.sqrt(b) - f3 * b - 1.5 * f2 * a1) / f1 if b > 0 else 0.0
    return b, a1, a2


def boundary_rows(path: EndClusteredPath, u: np.ndarray, start: PathState, end: PathState
                  ) -> CanonicalConstraint | None:
    """The equality rows of the ends in motion at the constraint points ``u`` (u[0] = 0,
    u[-1] = 1), one column per fixed time derivative; None when both ends are at rest.

    Each row is divided by its natural scale (b~ by its value, the s_ddot and s_dddot / s_dot
    rows by phi' b~ / 2, their coefficient of a1 or a2 times b~), so that they are O(1)
    whatever the units and the re-timing."""
    moving = [(w, st) for w, st in (("start", start), ("end", end)) if not st.is_rest]
    if not moving:
        return None
    k = fixed_count(path.order)
    E = u.size
    C = np.zeros((E, k, len(MONOMIALS)))
    lo = np.full((E, k), -np.inf)
    hi = np.full((E, k), np.inf)
    ib, ia1, ia2 = INDEX["b"], INDEX["a1"], INDEX["a2"]
    for which, st in moving:
        e = 0 if which == "start" else E - 1
        uu = np.array([u[e]])
        f1, f2, f3 = (float(path.phi(uu, j)[0]) for j in (1, 2, 3))
        sd, sdd, sddd = st.derivatives()
        b0 = (sd / f1) ** 2
        # a1 and a2 are of the size of b~ (per unit u): the rows that fix them are divided
        # by their coefficient of a1 (a2) times b~, so that they are O(1) in every state
        # however small phi' is at the end (a slow state: phi'(end) ~ lambda)
        r = 0.5 * f1 * b0
        C[e, 0, ib] = 1.0 / b0
        lo[e, 0] = hi[e, 0] = 1.0
        if k >= 2:
            C[e, 1, ib], C[e, 1, ia1] = f2 / r, 0.5 * f1 / r
            lo[e, 1] = hi[e, 1] = sdd / r
        if k >= 3:
            C[e, 2, ib], C[e, 2, ia1], C[e, 2, ia2] = f3 / r, 1.5 * f2 / r, 0.5 * f1 / r
            lo[e, 2] = hi[e, 2] = sddd / np.sqrt(b0) / r
    # the quantity of a boundary row is only nominal (docs of CanonicalConstraint.boundary)
    form = LinearForm(Quantity.LINK_ACCELERATION, False, C)
    label = "+".join(w for w, _ in moving)
    return CanonicalConstraint(form, lo, hi, boundary=label)


def state_on_retimed(path: EndClusteredPath, b: np.ndarray, a1: np.ndarray, a2: np.ndarray,
                     u: np.ndarray) -> tuple[np.ndarray, ...]:
    """(s, s_dot, s_ddot, s_dddot) at the re-timed coordinates u of the motion (b~, a1, a2)."""
    f1, f2, f3 = (path.phi(u, k) for k in (1, 2, 3))
    rb = np.sqrt(np.maximum(b, 0.0))
    return (path.phi(u), f1 * rb, f2 * b + 0.5 * f1 * a1,
            rb * (f3 * b + 1.5 * f2 * a1 + 0.5 * f1 * a2))


def free_state_intervals(c: CanonicalConstraint, e: int, fixed: dict[int, float]
                         ) -> tuple[np.ndarray | None, list[tuple[int, int, float, float]]]:
    """The rows of ``c`` at point ``e`` with the states ``fixed`` (index into STATES ->
    value) substituted.  Returns the values, per joint, of the rows that depend on no free
    state (NaN for the others), and for the rows that depend linearly on exactly one free
    state i: (joint, i, slope, offset), row = offset + slope x_i.  Rows with a product of
    free states are left out (the solver decides them); (None, []) for a velocity-level row
    when b~ itself is free."""
    if not isinstance(c.form, LinearForm):
        return None, []                       # a nonlinear spring's row: the solver's
    coeffs = c.form.coeffs[e]                 # (n, 11)
    n = coeffs.shape[0]
    values = np.full(n, np.nan)
    linear: list[tuple[int, int, float, float]] = []
    sq = 1.0
    if c.form.sqrt_b:
        if 0 not in fixed:
            return None, []
        sq = float(np.sqrt(max(fixed[0], 0.0)))
    for j in range(n):
        offset, slope, var, ok = 0.0, 0.0, -1, True
        for k, f in enumerate(FACTORS):
            a = float(coeffs[j, k])
            if a == 0.0:
                continue
            free = [i for i in f if i not in fixed]
            val = a * float(np.prod([fixed[i] for i in f if i in fixed]))
            if not free:
                offset += val
            elif len(free) == 1 and (var in (-1, free[0])):
                var, slope = free[0], slope + val
            else:
                ok = False
        if not ok:
            continue
        if var == -1:
            values[j] = sq * offset
        else:
            linear.append((j, var, sq * slope, sq * offset))
    return values, linear



#: default tolerance of :func:`path_state_from_robot`: rad (and rad/s, N m relative)
STATE_TOLERANCE = 1e-6


def _vector(field: str, value: object, n: int, names: list[str]) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InvalidInputError(field, "expected numbers", value=value) from None
    if v.shape != (n,):
        raise InvalidInputError(field, f"expected {n} values (one per joint)", value=v.tolist())
    bad = np.flatnonzero(~np.isfinite(v))
    if bad.size:
        raise InvalidInputError(field, "not finite", joint=names[int(bad[0])],
                                value=float(v[bad[0]]))
    return v


def _common_mode(robot: Robot, state: RobotState, field: str, tolerance: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """theta and theta_dot per joint from a state with one per motor
    (:attr:`Robot.motor_names`): a pair's two motors at theta_eq +- p (their mean, their
    difference checked against 2 p), the others as they are."""
    mn = robot.motor_names
    th_m = _vector(f"{field}.theta", state.theta, len(mn), mn)
    thd_m = _vector(f"{field}.theta_dot", state.theta_dot, len(mn), mn)
    th, thd = np.zeros(robot.n), np.zeros(robot.n)
    for j in range(robot.n):
        c = np.flatnonzero(robot.motor_joints == j)
        th[j], thd[j] = th_m[c].mean(), thd_m[c].mean()
        if c.size == 2:
            p = float(getattr(robot.springs[j], "preset"))
            for arr, want, what in ((th_m, 2 * p, "angles"), (thd_m, 0.0, "velocities")):
                gap = float(arr[c[0]] - arr[c[1]])
                if abs(gap - want) > tolerance * max(1.0, abs(want)):
                    raise InvalidInputError(f"{field}.theta" + ("" if what == "angles"
                                                                else "_dot"),
                                            f"the pair's motor {what} differ by {gap:.6g}, "
                                            f"not {want:.6g} (its preset held constant)",
                                            joint=robot.joint_names[j], value=gap)
    return th, thd


def _check_residual(field: str, residual: np.ndarray, scale: float, tol: float,
                    names: list[str], what: str) -> None:
    j = int(np.argmax(np.abs(residual)))
    if abs(residual[j]) > tol * max(1.0, scale):
        raise InvalidInputError(field, f"{what} (residual {residual[j]:.3g}, tolerance "
                                f"{tol * max(1.0, scale):.3g})", joint=names[j],
                                value=float(residual[j]))


def path_state_from_robot(robot: Robot, path: Path, state: RobotState, *,
                          tolerance: float = STATE_TOLERANCE, field: str = "start"
                          ) -> PathState:
    """The path state (s and its first three time derivatives) that a measured robot state
    implies on ``path``, with typed errors for a state that is off the path or inconsistent
    with the model.

    * s: the closest point of the path to q (dense sampling, then Newton on |q(s) - q|^2);
      off the path if the distance exceeds ``tolerance`` rad;
    * s_dot from q_dot = q' s_dot (least squares; the residual must vanish: q_dot tangent);
    * s_ddot from the elastic torque K (theta - q) = m s_ddot + c s_dot^2 + g (a nonlinear
      spring's psi(theta - q));
    * s_dddot from theta_dot = s_dot q' + K^-1 (d tau_e / dt) (d tau_e / dt =
      psi'(theta - q) (theta_dot - q_dot) for a nonlinear spring), with
      d tau_e / dt = s_dot m' s_ddot + m s_dddot + c' s_dot^3 + 2 c s_dot s_ddot + g' s_dot.

    The residuals of these over-determined (n equations, one unknown) fits are checked
    against ``tolerance`` times the size of the measured vector."""
    names = list(robot.joint_names)
    n = robot.n
    q = _vector(f"{field}.q", state.q, n, names)
    qd = _vector(f"{field}.q_dot", state.q_dot, n, names)
    if robot.has_pairs:         # one angle per motor: a pair's common mode theta_eq
        th, thd = _common_mode(robot, state, field, tolerance)
    else:
        th = _vector(f"{field}.theta", state.theta, n, names)
        thd = _vector(f"{field}.theta_dot", state.theta_dot, n, names)
    grid = np.linspace(0.0, 1.0, 2001)
    d = np.linalg.norm(np.asarray(path(grid, 0)) - q, axis=1)
    s = float(grid[int(np.argmin(d))])
    for _ in range(30):                         # Newton on f(s) = q'(s) . (q(s) - q)
        x = np.array([s])
        r, d1, d2 = (np.asarray(path(x, k))[0] for k in range(3))
        f, df = float(d1 @ (r - q)), float(d2 @ (r - q) + d1 @ d1)
        step = -f / df if df > 0 else 0.0
        s_new = float(np.clip(s + step, 0.0, 1.0))
        if abs(s_new - s) < 1e-15:
            break
        s = s_new
    dist = np.asarray(path(np.array([s]), 0))[0] - q
    if np.max(np.abs(dist)) > tolerance:
        j = int(np.argmax(np.abs(dist)))
        raise InvalidInputError(f"{field}.q", f"the configuration is not on the path: the "
                                f"closest point (s = {s:.6g}) is {np.max(np.abs(dist)):.3g} rad "
                                f"away (tolerance {tolerance:.3g})", joint=names[j],
                                value=float(q[j]))
    pd = project_dynamics(robot, path, np.array([s]))
    q1 = pd.q1[0]
    sd = float(q1 @ qd / (q1 @ q1))
    _check_residual(f"{field}.q_dot", qd - q1 * sd, float(np.abs(qd).max()), tolerance, names,
                    "the link velocity is not along the path tangent")
    if sd < -tolerance * max(1.0, float(np.abs(qd).max())):
        raise InvalidInputError(f"{field}.q_dot", "the link velocity points backwards along "
                                "the path", value=sd)
    sd = max(sd, 0.0)
    K = np.asarray(robot.stiffness, dtype=float)
    m, c, g = pd.m[0], pd.c[0], pd.g[0]
    springs = robot.springs
    x = th - q
    tau = K * x if robot.linear_springs else np.array(
        [s.psi(np.array([xi]))[0] for s, xi in zip(springs, x)])
    rhs = tau - c * sd ** 2 - g
    sdd = float(m @ rhs / (m @ m))
    _check_residual(f"{field}.theta", rhs - m * sdd, float(np.abs(tau).max()), tolerance,
                    names, "the spring torques (K (theta - q), or psi(theta - q)) are not those of any "
                    "acceleration along the path (the state is not consistent with the model)")
    rate = K if robot.linear_springs else np.array(
        [s.psi(np.array([xi]), 1)[0] for s, xi in zip(springs, x)])
    taud = rate * (thd - sd * q1)
    rhs = taud - (sd * pd.m1[0] * sdd + pd.c1[0] * sd ** 3 + 2 * c * sd * sdd + pd.g1[0] * sd)
    sddd = float(m @ rhs / (m @ m))
    _check_residual(f"{field}.theta_dot", rhs - m * sddd, float(np.abs(taud).max()),
                    tolerance, names, "the motor velocities are not those of any jerk along "
                    "the path (the state is not consistent with the model)")
    if sd == 0.0:
        if max(abs(sdd), abs(sddd)) > tolerance * max(1.0, float(np.abs(tau).max())):
            raise InvalidInputError(f"{field}.theta", "the robot is at rest on the path but "
                                    "its springs are not at their static deflection (a start "
                                    "from rest must be static)", value=(sdd, sddd))
        sdd = sddd = 0.0
    return PathState(sd, sdd, sddd, s)


#: a boundary state this close to a bound (relative to the bound's half-width) is accepted:
#: a state sampled from a plan whose bound is active lies on the bound up to the plan's own
#: accuracy between its constraint points (the dense contract's default, PEAK_TOLERANCE)
BOUNDARY_TOLERANCE = 1e-3


def _fixed_states(path: EndClusteredPath, which: str, state: PathState) -> dict[int, float]:
    b, a1, a2 = retimed_state(path, which, state)
    k = fixed_count(path.order)
    return {i: v for i, v in enumerate((b, a1, a2)) if i < k}


def end_state_violation(rows: list[CanonicalConstraint], path: EndClusteredPath, e: int,
                        which: str, state: PathState, joint_names: list[str] | None = None
                        ) -> tuple[CanonicalConstraint, int, float, float, float, str] | None:
    """The first bound the boundary state ``state`` at point ``e`` violates by more than
    BOUNDARY_TOLERANCE: (row, joint, value, lower, upper, what), or None.  Rows that depend
    on no free state are checked by value; the rows linear in one free state (e.g. a3 in the
    motor torque when s, s_dot .. s_dddot are fixed) each leave it an interval, and the
    intervals must meet."""
    fixed = _fixed_states(path, which, state)
    lo_x: dict[int, tuple[float, CanonicalConstraint, int, float, float]] = {}
    hi_x: dict[int, tuple[float, CanonicalConstraint, int, float, float]] = {}
    for c in rows:
        values, linear = free_state_intervals(c, e, fixed)
        if values is None:
            continue
        lo, hi = c.lower[e], c.upper[e]
        tol = BOUNDARY_TOLERANCE * 0.5 * (hi - lo)
        for j, v in enumerate(values):
            if np.isfinite(v) and not (lo[j] - tol[j] <= v <= hi[j] + tol[j]):
                return c, j, float(v), float(lo[j]), float(hi[j]), "value"
        for j, i, slope, off in linear:
            if slope == 0.0:
                if not (lo[j] - tol[j] <= off <= hi[j] + tol[j]):
                    return c, j, off, float(lo[j]), float(hi[j]), "value"
                continue
            a, b = (lo[j] - tol[j] - off) / slope, (hi[j] + tol[j] - off) / slope
            a, b = min(a, b), max(a, b)
            if i not in lo_x or a > lo_x[i][0]:
                lo_x[i] = (a, c, j, slope, off)
            if i not in hi_x or b < hi_x[i][0]:
                hi_x[i] = (b, c, j, slope, off)
    for i in lo_x:
        a, ca_, ja, _, _ = lo_x[i]
        b, cb, jb, slope, off = hi_x[i]
        if a > b + 1e-12 * max(1.0, abs(a), abs(b)):
            # the row of the upper end, at the least value of the free state the other allows
            v = off + slope * a
            return (cb, jb, float(v), float(cb.lower[e, jb]), float(cb.upper[e, jb]),
                    f"no admissible {('b', 'a1', 'a2', 'a3')[i]} (it is also bounded by "
                    f"{ca_.key} of "
                    f"{_column_name(ca_, ja, joint_names)}): value")
    return None


def _column_name(c: CanonicalConstraint, j: int, joint_names: list[str] | None) -> str:
    if c.columns is not None:
        return c.columns[j]
    return f"joint {j if joint_names is None else joint_names[j]}"


def admit_boundary(rows: list[CanonicalConstraint], path: EndClusteredPath,
                   start: PathState, end: PathState) -> list[CanonicalConstraint]:
    """The rows with the bound widened, at an end point in motion, to the boundary state's
    own value where that lies outside by less than BOUNDARY_TOLERANCE (so that re-planning
    from a state on an active bound is not infeasible by round-off)."""
    out = []
    for c in rows:
        lo, hi = c.lower, c.upper
        for which, st in (("start", start), ("end", end)):
            if st.is_rest:
                continue
            e = 0 if which == "start" else lo.shape[0] - 1
            values, _ = free_state_intervals(c, e, _fixed_states(path, which, st))
            if values is None:
                continue
            tol = BOUNDARY_TOLERANCE * 0.5 * (hi[e] - lo[e])
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(values) & (values >= lo[e] - tol) & (values <= hi[e] + tol)
            if not ok.any():
                continue
            if lo is c.lower:
                lo, hi = lo.copy(), hi.copy()
            lo[e] = np.where(ok, np.minimum(lo[e], np.where(ok, values, np.inf)), lo[e])
            hi[e] = np.where(ok, np.maximum(hi[e], np.where(ok, values, -np.inf)), hi[e])
        out.append(c if lo is c.lower else replace(c, lower=lo, upper=hi))
    return out


def plan_state_at(b: PiecewiseQuartic, path: EndClusteredPath, t: float, duration: float
                  ) -> tuple[float, float, float, float]:
    """(s, s_dot, s_ddot, s_dddot) of the motion b(u) at time t (typed error outside
    [0, duration]); s in the coordinate of ``path.base``."""
    try:
        tt = float(t)
    except (TypeError, ValueError):
        raise InvalidInputError("t", "must be a number", value=t) from None
    if not (np.isfinite(tt) and -1e-12 <= tt <= duration + 1e-12):
        raise InvalidInputError("t", f"must lie in [0, T] = [0, {duration:.6g}] s", value=t)
    tt = min(max(tt, 0.0), duration)
    u = b.u_of_t(np.array([tt]))
    st = b.states(u)
    s, sd, sdd, sddd = state_on_retimed(path, st[0], st[1], st[2], u)
    return float(s[0]), float(sd[0]), float(sdd[0]), float(sddd[0])


#: the boundary states of one plan (None: rest), in the coordinate of the path it plans on
Ends = tuple[PathState | None, PathState | None]

#: a start state on a :class:`SubPath` whose ``s`` is the sub-path's s0 to this (absolute, in
#: the parent's coordinate) is a state of the parent path at the sub-path's start
#: (:func:`resolve_boundary`); s is a double in [0, 1]: 1e-12 is a few thousand ulps
PARENT_S_TOLERANCE = 1e-12


def resolve_boundary(robot: Robot, path: Path, start: PathState | RobotState | None,
                     end: PathState | None) -> tuple[Path, Ends, tuple[float, float]]:
    """The path to plan on, the boundary states in its coordinate and the part [s0, 1] of
    ``path`` it covers: a measured robot state is converted
    (:func:`path_state_from_robot`), and a start with s > 0 (a re-plan) plans the sub-path
    from s (:class:`flextopp.path.states.SubPath`, the states scaled to it).

    ``path`` a :class:`SubPath` and ``start.s`` its ``s0`` (to PARENT_S_TOLERANCE): the
    state is one of the parent path (``plan.state_at`` on the parent, then
    ``plan(SubPath(parent, state.s), start=state)``), converted by :meth:`SubPath.state`
    and planned from the sub-path's start (``end`` stays in the coordinate of ``path``)."""
    if isinstance(start, RobotState):
        start = path_state_from_robot(robot, path, start, field="start")
    if start is not None and not isinstance(start, PathState):
        raise InvalidInputError("start", "expected a flextopp PathState or RobotState",
                                value=type(start).__name__)
    if end is not None and not isinstance(end, PathState):
        raise InvalidInputError("end", "expected a flextopp PathState",
                                value=type(end).__name__)
    if end is not None:
        end = end.validated("end")
        if end.s is not None and end.s != 1.0:
            raise InvalidInputError("end.s", "an end state holds at s = 1", value=end.s)
    if start is None:
        return path, (None, end), (0.0, 1.0)
    start = start.validated("start")
    if (isinstance(path, SubPath) and start.s is not None
            and abs(float(start.s) - float(path.s0)) <= PARENT_S_TOLERANCE):
        # plan(SubPath(parent, state.s), start=state): the state (from plan.state_at on the
        # parent) holds at the sub-path's start, in the parent's coordinate
        return path, (path.state(start), end), (0.0, 1.0)
    s0 = 0.0 if start.s is None else float(start.s)
    if s0 == 0.0:
        return path, (start, end), (0.0, 1.0)
    if s0 > 1.0 - 1e-6:
        raise InvalidInputError("start.s", "the start lies at the end of the path: nothing "
                                "is left to plan", value=s0)
    sub = SubPath(path, s0)
    return sub, (sub.state(start), None if end is None else sub.state(end)), (s0, 1.0)


class SampledMotion:
    """The motion b(u) of a plan on its re-timed ``path``, whose base is the part ``span``
    = [a, e] of the path given to that plan (:attr:`PathState.origin` of a state sampled
    from it).  Called with s in that path's coordinate: the path speed s_dot(s)."""

    def __init__(self, b: PiecewiseQuartic, path: EndClusteredPath,
                 span: tuple[float, float], seed: object | None = None) -> None:
        self.b, self.path, self.span = b, path, (float(span[0]), float(span[1]))
        #: the plan's solver state (:attr:`flextopp.Plan.seed`): a re-plan from a state of
        #: this motion starts from it (docs/method.md §12)
        self.seed = seed
        self._ud = np.linspace(0.0, 1.0, 16 * b.grid.N + 1)
        self._sd = path.phi(self._ud)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        a, e = self.span
        sigma = np.clip((np.asarray(s, dtype=float) - a) / (e - a), 0.0, 1.0)
        u = np.atleast_1d(np.interp(sigma, self._sd, self._ud)).ravel()
        sig = np.broadcast_to(sigma, np.shape(sigma)).ravel()
        live = np.arange(u.size)
        for _ in range(60):   # Newton on phi(u) = sigma: linear near an end at rest (a root
            # of order p of phi - sigma), ratio (p - 1) / p
            ul = u[live]
            f1 = self.path.phi(ul, 1)
            step = np.where(f1 > 1e-12, (self.path.phi(ul) - sig[live])
                            / np.maximum(f1, 1e-12), 0.0)
            # a point is left once its step is within 4 ulp of it (converged to round-off:
            # further steps change nothing, or flip it between neighbouring doubles)
            moved = np.abs(step) > 4.0 * np.finfo(float).eps * np.maximum(np.abs(ul), 1e-300)
            if not moved.any():
                break
            u[live] = np.clip(ul - step, 0.0, 1.0)
            live = live[moved]
        u = u.reshape(np.shape(sigma))
        return (e - a) * self.path.phi(u, 1) * np.sqrt(np.maximum(self.b.states(u)[0], 0.0))

    def remainder_start(self, s: float) -> float:
        """x_t = 1 - u_t of the point s (< e = 1) of the path given to the plan: the root of
        R(x) = 1 - phi(1 - x) = (1 - s) / (1 - a), by bisection (R increases; read from the
        end, so that a point 1e-12 before it is located to round-off)."""
        a, e = self.span
        r = (1.0 - float(s)) / (1.0 - a)
        lo, hi = 0.0, 1.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                break
            if float(self.path._rev(mid)) < r:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)
