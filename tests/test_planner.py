"""The planners R, IC, ED against independent continuous-time optima, dense verification,
statuses, sampling and exports."""

import json

import numpy as np
import pytest
from scipy.integrate import quad

import flextopp as ft
from flextopp.verify import normalised
from oracles import elastic_time_domain_ocp, snap_limited_lp, time_domain_signals, toppra_r
from tolerances import DURATION_REL, PEAK, PEAK_TIME_DOMAIN, T_REL, T_REL_STEP_BOUND

ALL_CASES = [("qb-2dof", "r"), ("qb-2dof", "ic"), ("qb-2dof", "ed"),
             ("qb-2dof-vertical", "ed"), ("panda-sea", "ed")]


def test_r_matches_bang_coast_bang_closed_form(get_plan):
    # straight path, both joints pi/2, torque inactive: T = D / v + v / a
    T = np.pi / 2 / 6.0 + 6.0 / 50.0
    p = get_plan("qb-2dof", "r")
    assert p.status is ft.Status.OPTIMAL
    assert abs(p.duration - T) <= T_REL * T
    # the rigid torque is not active here (it would change T): the closed form applies
    assert p.verification.peak("rigid_torque") < 0.99


@pytest.mark.parametrize("name", ["qb-2dof-vertical", "panda-sea"])
def test_r_matches_toppra(get_case, get_plan, name):
    c = get_case(name)
    # toppra converges at first order in its grid; at 2000 intervals it is within ~1e-6
    ref = toppra_r(c.robot, c.path, c.bounds, 2000)
    p = get_plan(name, "r")
    assert abs(p.duration - ref) <= T_REL * ref, (p.duration, ref)


def test_ic_matches_time_grid_lp(get_plan):
    D = np.pi / 2   # both joints move pi/2 with equal bounds: a 1-D problem in s
    ref = snap_limited_lp(1.0, 6.0 / D, 50.0 / D, 400.0 / D, 500.0 / D, steps=400)
    p = get_plan("qb-2dof", "ic")
    assert abs(p.duration - ref) <= T_REL * ref, (p.duration, ref)


#: the OCP's smooth start over T_guess: its default 2 s, or for the vertical arm the plan's T
#: (the same optimum to 1e-15 from either start, in 8.6 s against 84 s there; on qb-2dof the
#: default is the faster, 3.8 s against 12.9 s)
@pytest.mark.parametrize("name,gy,guess", [("qb-2dof", 0.0, None),
                                           ("qb-2dof-vertical", -9.81, "plan")])
def test_ed_matches_time_domain_ocp(get_case, get_plan, name, gy, guess):
    c = get_case(name)
    bounds = dict(link_velocity=6.0, link_acceleration=50.0, motor_angle=1.75,
                  motor_velocity=3.0, motor_torque=3.0, elastic_deflection=np.pi)
    p = get_plan(name, "ed")
    ref = elastic_time_domain_ocp(c.path.q_start, c.path.q_end, c.robot.stiffness,
                                  c.robot.motor_inertia, gy, bounds, steps=200,
                                  T_guess=2.0 if guess is None else p.duration)
    assert abs(p.duration - ref) <= T_REL * ref, (p.duration, ref)


def test_ed_panda_grid_refinement(get_plan):
    coarse, fine = get_plan("panda-sea", "ed"), get_plan("panda-sea", "ed", 450)
    assert fine.status is ft.Status.OPTIMAL
    assert abs(coarse.duration - fine.duration) <= T_REL * fine.duration


@pytest.mark.parametrize("name,method", ALL_CASES)
def test_peaks_within_bounds_in_the_time_domain(get_plan, name, method):
    """The method's bounds hold on the executed-at-20-kHz trajectory recomputed in time
    (independent of flextopp's signal formulas), and agree with the plan's own check."""
    p = get_plan(name, method)
    assert p.status is ft.Status.OPTIMAL, p.message
    td = time_domain_signals(p)
    v = p.verification
    for q in v.constrained:
        lo, hi = p.bounds.get(q).at(td["s"])
        peak = float(normalised(td[q], lo, hi).max())
        assert peak <= PEAK + PEAK_TIME_DOMAIN, (q, peak)
        assert abs(peak - v.peak(q)) <= PEAK_TIME_DOMAIN, (q, peak, v.peak(q))
    # at least one bound of the method is active: the plan is not merely feasible
    assert max(v.peak(q) for q in v.constrained) >= 0.999


def test_rigid_plan_violates_motor_bounds(get_plan):
    """The paper's point (Table I): R's motor velocity and torque are far beyond bounds."""
    v = get_plan("qb-2dof", "r").verification
    assert v.peak("motor_velocity") > 10 and v.peak("motor_torque") > 100
    ed = get_plan("qb-2dof", "ed").verification
    assert ed.peak("motor_velocity") <= PEAK and ed.peak("motor_torque") <= PEAK


@pytest.mark.parametrize("name,method", [("qb-2dof", "ed"), ("panda-sea", "ed"),
                                         ("qb-2dof", "r")])
def test_duration_is_true_time(get_plan, name, method):
    p = get_plan(name, method)
    g = p.b.grid

    def inv_sqrt_b(u):
        return 1.0 / np.sqrt(p.b.states(np.array([u]))[0][0])

    T = sum(quad(inv_sqrt_b, g.u[j], g.u[j + 1], epsabs=0, epsrel=1e-12)[0]
            for j in range(g.N))
    assert abs(p.duration - T) <= DURATION_REL * T


def test_sample_is_consistent(get_case, get_plan):
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ed")
    tr = p.sample(1000.0)
    # the time grid is k / rate with T appended: steps equal 1 ms up to round-off
    assert tr.t[0] == 0 and abs(tr.t[-1] - p.duration) < 1e-12
    assert np.allclose(np.diff(tr.t)[:-1], 1e-3, rtol=0, atol=1e-12)
    # starts and ends at the path's ends (u_of_t inverts t(u) at t = 0 and t = T)
    assert np.allclose(tr.q[0], c.path.q_start, atol=1e-9)
    assert np.allclose(tr.q[-1], c.path.q_end, atol=1e-9)
    # s_dot integrates to s (trapezoid at 1 kHz: error ~ dt^2 * max|s'''| ~ 1e-4)
    s_int = np.concatenate([[0], np.cumsum(np.diff(tr.t) * 0.5 * (tr.s_dot[1:] + tr.s_dot[:-1]))])
    assert np.abs(s_int - tr.s).max() < 1e-4
    # theta_dot integrates to theta (same reason)
    th, thd = tr.signals["motor_angle"], tr.signals["motor_velocity"]
    th_int = th[0] + np.concatenate([np.zeros((1, 2)),
                                     np.cumsum(np.diff(tr.t)[:, None] * 0.5 * (thd[1:] + thd[:-1]),
                                               axis=0)])
    assert np.abs(th_int - th).max() < 1e-4


def test_exports(get_plan, tmp_path):
    p = get_plan("qb-2dof", "ed")
    tr = p.sample(500.0)
    tr.to_csv(tmp_path / "t.csv")
    head = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    for col in ("t [s]", "s [1]", "q:J1 [rad]", "q:J2 [rad]", "theta_dot:J2 [rad/s]",
                "tau_m:J1 [N*m]", "theta:J1 [rad]", "delta:J2 [rad]"):
        assert col in head
    data = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    assert data.shape == (tr.t.size, len(head))
    assert np.allclose(data[:, head.index("tau_m:J1 [N*m]")], tr.signals["motor_torque"][:, 0])
    tr.to_npz(tmp_path / "t.npz")
    z = np.load(tmp_path / "t.npz")
    assert np.allclose(z["theta_dot_2"], tr.signals["motor_velocity"][:, 1])
    js = json.loads(p.to_json(tmp_path / "p.json"))
    assert js["status"] == "optimal" and js["method"] == "ED" and js["grid"] == 150
    assert set(js["peaks"]) >= {"link_velocity", "link_acceleration", "link_jerk", "link_snap",
                                "motor_angle", "motor_velocity", "motor_torque",
                                "elastic_deflection"}


def test_infeasible_motor_angle_at_rest(get_case):
    c = get_case("qb-2dof-vertical")
    b = ft.Bounds(**{**c.bounds.__dict__, "motor_angle": ft.Bound.symmetric([0.7, 1.75])})
    p = ft.plan(c.robot, c.path, b, "ed")
    assert p.status is ft.Status.INFEASIBLE
    inf = p.infeasibility
    # static motor angle q + K^-1 g at both ends, from Pinocchio's gravity torque
    ends = np.vstack([c.path.q_start, c.path.q_end])
    theta = ends + c.robot.static_elastic_torque(ends) / c.robot.stiffness
    bad_end = int(np.flatnonzero(np.abs(theta[:, 0]) > 0.7)[0])
    assert (inf.quantity, inf.joint) == ("motor_angle", "J1")
    assert inf.s == float(bad_end)
    assert inf.value == pytest.approx(theta[bad_end, 0], rel=1e-9)   # same RNEA: round-off
    assert p.b is None and np.isnan(p.duration)


def test_infeasible_torque_below_gravity(get_case):
    c = get_case("qb-2dof-vertical")
    ends = np.vstack([c.path.q_start, c.path.q_end])
    g = np.abs(c.robot.static_elastic_torque(ends))      # static gravity torque at rest
    tau = np.array([0.5 * (g[0, 0] + g[1, 0]), 3.0])     # joint 1: between the two ends
    b = ft.Bounds(**{**c.bounds.__dict__, "motor_torque": ft.Bound.symmetric(tau)})
    p = ft.plan(c.robot, c.path, b, "ed")
    assert p.status is ft.Status.INFEASIBLE
    inf = p.infeasibility
    assert (inf.quantity, inf.joint) == ("motor_torque", "J1")
    assert inf.s == float(np.argmax(g[:, 0]))
    assert abs(inf.value) == pytest.approx(g[:, 0].max(), rel=1e-9)   # same RNEA: round-off


def test_extra_quantities_and_s_dependent_bounds(get_case, get_plan):
    c = get_case("qb-2dof")
    # ED plus a link jerk bound: slower than plain ED, jerk within its bound
    bj = ft.Bounds(**{**c.bounds.__dict__, "link_jerk": ft.Bound.symmetric(100.0)})
    p = ft.plan(c.robot, c.path, bj, "ed", extra=["link_jerk"])
    assert p.status is ft.Status.OPTIMAL
    assert p.verification.peak("link_jerk") <= PEAK
    assert p.duration > get_plan("qb-2dof", "ed").duration
    # velocity bound tabulated in s: 6 rad/s, 3 rad/s on the middle part
    st = np.array([0.0, 0.4, 0.4 + 1e-6, 0.6, 0.6 + 1e-6, 1.0])
    v = np.array([6, 6, 3, 3, 6, 6], float)[:, None].repeat(2, axis=1)
    bv = ft.Bounds(**{**c.bounds.__dict__, "link_velocity": ft.Bound(-v, v, st)})
    pv = ft.plan(c.robot, c.path, bv, "r")
    assert pv.status is ft.Status.OPTIMAL
    # closed form (torque inactive): accelerate at a to v1 and brake to 3 rad/s at the slow
    # zone, which starts 0.4 * pi/2 rad in; cross it at 3 rad/s; mirror
    a, D = 50.0, np.pi / 2
    x1 = (9.0 + 2 * a * 0.4 * D) / (4 * a)          # where accelerating meets braking
    v1 = np.sqrt(2 * a * x1)
    T = 2 * (v1 / a + (v1 - 3.0) / a) + 0.2 * D / 3.0
    assert abs(pv.duration - T) <= T_REL_STEP_BOUND * T, (pv.duration, T)
    tr = pv.sample(2000.0)
    mid = (tr.s > 0.41) & (tr.s < 0.59)
    assert np.abs(tr.signals["link_velocity"][mid]).max() <= 3.0 * PEAK
    before = (tr.s > 0.36) & (tr.s < 0.39)          # still above 3 rad/s just before the zone
    assert np.abs(tr.signals["link_velocity"][before]).max() > 3.5


def test_end_conditions_follow_the_highest_bounded_derivative(get_plan):
    # ED bounds the motor torque (order 4): the first three derivatives of s vanish at both
    # ends, so the motor starts and stops at rest.  R bounds the acceleration (order 2): it
    # jumps at the ends, as in the classical rigid problem (T is the bang-coast-bang one).
    ed = get_plan("qb-2dof", "ed").sample(1000.0)
    for key in ("motor_velocity", "link_acceleration", "link_jerk"):
        assert np.abs(ed.signals[key][[0, -1]]).max() < 1e-9      # round-off
    r = get_plan("qb-2dof", "r").sample(1000.0)
    assert np.abs(r.signals["link_acceleration"][0]).min() > 0.99 * 50.0


def test_elastic_torque_bound_is_verified(get_case):
    c = get_case("qb-2dof")
    b = ft.Bounds(**{**c.bounds.__dict__, "elastic_torque": ft.Bound.symmetric(0.5)})
    p = ft.plan(c.robot, c.path, b, "ed", extra=["elastic_torque"])
    assert "elastic_torque" in p.verification.constrained
    assert p.verification.peak("elastic_torque") <= PEAK
    assert p.verification.peak("elastic_torque") >= 0.999     # it binds (ED alone: 0.74 N m)


def test_interior_infeasibility_is_reported(get_case):
    """Motor angle >= 0.5 rad around s = 0.5, where q is within 0.08 rad of 0, needs a
    deflection |theta - q| >= 0.42 rad there, but the deflection is bounded by 0.2 rad."""
    c = get_case("qb-2dof")
    st = np.array([0.0, 0.45, 0.55, 1.0])
    lo = np.array([[-1.75, -1.75], [0.5, -1.75], [0.5, -1.75], [-1.75, -1.75]])
    hi = np.full((4, 2), 1.75)
    b = ft.Bounds(**{**c.bounds.__dict__, "motor_angle": ft.Bound(lo, hi, st),
                     "elastic_deflection": ft.Bound.symmetric(0.2)})
    p = ft.plan(c.robot, c.path, b, "ed")
    assert p.status is ft.Status.INFEASIBLE, p.message
    assert p.infeasibility is not None and p.infeasibility.violated
    assert p.infeasibility.quantity in ("motor_angle", "elastic_deflection")
    assert 0.3 < p.infeasibility.s < 0.7


def test_jerk_limited_matches_ruckig(get_case):
    """Link velocity, acceleration and jerk bounds on the straight path (rigid torque made
    inactive): a 1-D jerk-limited rest-to-rest move, which Ruckig solves in closed form."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory
    c = get_case("qb-2dof")
    inp = InputParameter(1)
    inp.current_position, inp.target_position = [-np.pi / 4], [np.pi / 4]
    inp.current_velocity = inp.current_acceleration = [0.0]
    inp.target_velocity = inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [6.0], [50.0], [400.0]
    traj = Trajectory(1)
    assert Ruckig(1).calculate(inp, traj) == Result.Working
    b = ft.Bounds(link_velocity=ft.Bound.symmetric(6.0), link_acceleration=ft.Bound.symmetric(50.0),
                  link_jerk=ft.Bound.symmetric(400.0))
    p = ft.plan(c.robot, c.path, b, "bounds")        # exactly these three bounds
    assert p.status is ft.Status.OPTIMAL
    assert p.constrained == (ft.Quantity.LINK_VELOCITY, ft.Quantity.LINK_ACCELERATION,
                             ft.Quantity.LINK_JERK)
    assert abs(p.duration - traj.duration) <= T_REL * traj.duration, (p.duration, traj.duration)


def test_rigid_method_without_torque_bound_is_kinematic(get_case):
    """R with only link velocity and acceleration bounds on the straight path: the
    bang-coast-bang double integrator, T = L / v + v / a (closed form), and a torque bound
    that is not given is not constrained."""
    c = get_case("qb-2dof")
    v, a, L = 6.0, 50.0, np.pi / 2
    b = ft.Bounds(link_velocity=ft.Bound.symmetric(v), link_acceleration=ft.Bound.symmetric(a))
    p = ft.plan(c.robot, c.path, b, "r")
    assert p.status is ft.Status.OPTIMAL
    assert p.constrained == (ft.Quantity.LINK_VELOCITY, ft.Quantity.LINK_ACCELERATION)
    assert abs(p.duration - (L / v + v / a)) <= T_REL * (L / v + v / a)


def test_bounds_method_needs_a_bound(get_case):
    c = get_case("qb-2dof")
    with pytest.raises(ft.InvalidInputError, match="at least one bound"):
        ft.plan(c.robot, c.path, ft.Bounds(), "bounds")


def test_grid_solution_is_consistent(get_plan):
    p = get_plan("qb-2dof", "ed")
    g = p.grid_solution()
    assert g["s"][0] == 0.0 and g["s"][-1] == 1.0 and np.all(np.diff(g["s"]) > 0)
    assert g["t"][-1] == pytest.approx(p.duration, rel=1e-12)   # the same quadrature
    # rest to rest in the paper's variables: b = alpha1 = 0 at both ends (round-off)
    assert np.abs(g["b"][[0, -1]]).max() < 1e-12 and np.abs(g["alpha1"][[0, -1]]).max() < 1e-9
    # node times and speeds agree: ds = s_dot dt per interval by the trapezoid rule, whose
    # error dt^3 max|d^3 s/dt^3| / 12 is below 1e-4 on this grid
    dt = np.diff(g["t"])
    ds = np.diff(g["s"])
    mid = 0.5 * (g["s_dot"][1:] + g["s_dot"][:-1])
    assert np.abs(ds - mid * dt).max() < 1e-4


@pytest.mark.parametrize("seed", range(5))
def test_the_refinement_adds_the_overshoots_beside_a_bad_peak(seed):
    # _beside against a loop over the points: within ARC_INTERVALS intervals of the grid
    # (intervals counted by index, on a non-uniform grid, points on the nodes included)
    from flextopp.planner import ARC_INTERVALS, _beside
    from flextopp.transcription.quartic import Grid
    rng = np.random.default_rng(seed)
    grid = Grid(np.concatenate([[0.0], np.sort(rng.uniform(0, 1, 30)), [1.0]]))
    u = np.sort(np.concatenate([rng.uniform(0, 1, 200), grid.u[::3]]))
    bad = rng.uniform(size=u.size) < 0.03
    j, _ = grid.locate(u)
    ref = np.array([any(abs(int(j[i]) - int(j[k])) <= ARC_INTERVALS for k in np.flatnonzero(bad))
                    for i in range(u.size)])
    got = _beside(grid, u, bad)
    assert np.array_equal(got, ref) and got[bad].all()
    assert not _beside(grid, u, np.zeros(u.size, dtype=bool)).any()
