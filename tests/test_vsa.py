"""Antagonistic variable-stiffness actuators (two motors per joint, qbmove-like): the pair's
law against its closed form, its rows against a second formulation (the pair's common mode
with the motors' bounds moved onto it), plans against IPOPT on the same NLP, an independent
time-domain optimal control with two motors per joint and a time-domain recomputation of
every motor's signals, and an infeasibility that names the motor."""

from __future__ import annotations

import numpy as np
import pytest

import flextopp as ft
from flextopp.model.pairs import AntagonisticPair
from flextopp.model.spring_specs import spring_from_spec
from flextopp.model.springs import (QBMOVE_A, QBMOVE_K, PolynomialSpring,
                                    SinhSpring)

from oracles import elastic_time_domain_ocp, time_domain_signals


@pytest.fixture(scope="module")
def case():
    return ft.load_case("qb-2dof")


def presets(K):
    """The presets p with 2 k a cosh(a p) = K: the paper's stiffness at rest."""
    return [float(np.arccosh(k / (2 * QBMOVE_K * QBMOVE_A)) / QBMOVE_A) for k in K]


@pytest.fixture(scope="module")
def vsa_robot(case):
    return case.robot.with_springs([AntagonisticPair.qbmove(p)
                                    for p in presets(case.robot.stiffness)])


#: each motor's angle within +-2.35 rad (the paper's 1.75 plus room for the preset), its
#: spring's deflection within the qbmove's 0.8 rad, a motor torque bound that is active
BOUNDS = dict(link_velocity=6.0, link_acceleration=50.0, motor_angle=2.35,
              motor_velocity=3.0, motor_torque=1.5, elastic_deflection=0.8)


@pytest.fixture(scope="module")
def vsa_plan(case, vsa_robot):
    return ft.plan(vsa_robot, case.path, ft.Bounds(**BOUNDS), "ed")


def test_pair_law_is_its_two_springs():
    x = np.linspace(-0.3, 0.3, 13)
    k, a, p = QBMOVE_K, QBMOVE_A, 0.55
    pair = AntagonisticPair.qbmove(p)
    # the closed form 2 k cosh(a p) sinh(a x) (round-off: one product against two sinh)
    np.testing.assert_allclose(pair.psi(x), 2 * k * np.cosh(a * p) * np.sinh(a * x),
                               rtol=1e-13, atol=1e-17)
    gen = AntagonisticPair(PolynomialSpring((1.0, 0.0, 15.0)), 0.2)
    phi = gen.spring
    np.testing.assert_allclose(gen.psi(x), phi.psi(x + 0.2) + phi.psi(x - 0.2), rtol=1e-14)
    # each motor's spring torque at the link's elastic torque E: their sum is E, the first
    # is phi(h(E) + p) (h from the Newton inverse of the pair's law)
    for law in (pair, gen):
        E = np.linspace(-1.0, 1.0, 9) * law.rest_stiffness * 0.1
        s1, s2 = law.motor_jet(E, 1, 0)[0], law.motor_jet(E, -1, 0)[0]
        np.testing.assert_allclose(s1 + s2, E, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(s1, law.spring.psi(law.inverse(E) + law.preset), rtol=1e-13)
    # the case-file form round-trips
    assert spring_from_spec(pair.to_spec()) == pair
    assert spring_from_spec(gen.to_spec()) == gen


def test_motor_columns_name_both_motors(vsa_robot):
    assert vsa_robot.motor_names == ["J1.m1", "J1.m2", "J2.m1", "J2.m2"]
    mixed = vsa_robot.with_springs([AntagonisticPair.qbmove(0.6), SinhSpring(0.1, 9.0)])
    assert mixed.motor_names == ["J1.m1", "J1.m2", "J2"]
    assert list(mixed.motor_joints) == [0, 0, 1] and list(mixed.motor_sides) == [1, -1, 0]


def test_without_a_torque_bound_a_pair_plans_as_its_common_mode(case, vsa_robot):
    # a second formulation: with a constant preset both motors move as theta_eq +- p, so
    # bounds on each motor's angle and spring deflection are bounds on theta_eq and on
    # q - theta_eq moved by p; the pair's common mode is one sinh spring of one motor
    # (SinhSpring.antagonistic).  Without a torque bound (whose two motors differ) the two
    # problems are the same NLP in other rows: both solved to tol 1e-9, T within ~1e-8
    p = np.array([s.preset for s in vsa_robot.springs])
    lo_th, hi_th, dmax = -1.6, 1.9, 0.75
    given = dict(link_velocity=6.0, link_acceleration=50.0, motor_velocity=3.0)
    a = ft.plan(vsa_robot, case.path, ft.Bounds(
        **given, motor_angle=ft.Bound(np.full(2, lo_th), np.full(2, hi_th)),
        elastic_deflection=dmax), "bounds")
    common = case.robot.with_springs([SinhSpring.antagonistic(QBMOVE_K, QBMOVE_A, x)
                                      for x in p])
    b = ft.plan(common, case.path, ft.Bounds(
        **given, motor_angle=ft.Bound(lo_th + p, hi_th - p),
        elastic_deflection=ft.Bound(-dmax + p, dmax - p)), "bounds")
    assert a.status is b.status is ft.Status.OPTIMAL
    assert a.duration == pytest.approx(b.duration, rel=1e-8)
    # the motors' angles are the common mode's motor angle +- p
    ua = a.sample(500.0).signals["motor_angle"]
    ub = b.sample(500.0).signals["motor_angle"]
    assert ua.shape[1] == 4
    n = min(len(ua), len(ub))
    np.testing.assert_allclose(ua[:n, [0, 2]] - p, ub[:n], atol=1e-5)     # (T within 1e-8)
    np.testing.assert_allclose(ua[:n, [1, 3]] + p, ub[:n], atol=1e-5)


@pytest.mark.slow      # (15-30 s: IPOPT's NLP of the pair's rows is built and solved)
def test_banded_and_ipopt_agree_on_the_pair_nlp(case, vsa_robot, vsa_plan):
    ip = ft.plan(vsa_robot, case.path, ft.Bounds(**BOUNDS), "ed",
                 options=ft.PlanOptions(solver="ipopt"))
    assert vsa_plan.status is ip.status is ft.Status.OPTIMAL
    # the same NLP, two solvers at tol 1e-9: ~1e-9
    assert vsa_plan.duration == pytest.approx(ip.duration, rel=1e-8)


@pytest.mark.slow
def test_banded_and_ipopt_agree_on_a_polynomial_pair(case):
    # a pair of polynomial springs: IPOPT lifts h(E), each motor's torque phi(d +- p)
    poly = case.robot.with_springs([AntagonisticPair(PolynomialSpring((1.0, 0.0, 15.0)),
                                                     0.2)] * 2)
    a = ft.plan(poly, case.path, ft.Bounds(**BOUNDS), "ed")
    b = ft.plan(poly, case.path, ft.Bounds(**BOUNDS), "ed",
                options=ft.PlanOptions(solver="ipopt"))
    assert a.status is b.status is ft.Status.OPTIMAL
    # the same refined NLP (371 points each), two solvers at tol 1e-9: T within the
    # barrier's bias at that tolerance, measured 8.6e-8 here (9e-10 before the kernels'
    # arithmetic changed at round-off: the solve ends at another point within the
    # tolerance's reach; 5.9e-8 on qb-2dof ED, docs/bench/banded.md); 1e-7
    assert a.duration == pytest.approx(b.duration, rel=1e-7)


def test_pair_plan_against_time_domain_optimal_control(case, vsa_robot, vsa_plan):
    assert vsa_plan.status is ft.Status.OPTIMAL
    # the torque bound is active on a motor: the two motors' torques matter
    assert vsa_plan.verification.peaks["motor_torque"].max() > 0.99
    q0, q1 = case.path.q_start, case.path.q_end
    pairs = [(QBMOVE_K, QBMOVE_A, s.preset) for s in vsa_robot.springs]
    # with two motors per joint the time-domain problem has several local optima (from a
    # smooth start IPOPT ends at 0.746-0.84 s, above the plan's 0.7395 s); started from the
    # plan's s(t) it finds the one next to it: the plan's feasibility and local optimality in
    # an independent discretisation (piecewise constant snap, every motor's rows from
    # CasADi's own derivatives).  Its T falls as 1/steps toward the plan's (measured
    # +0.127 %, +0.078 %, +0.052 % at 200, 300, 400 steps): at 300 within the 0.1 % target
    T = elastic_time_domain_ocp(q0, q1, vsa_robot.stiffness, vsa_robot.motor_inertia, 0.0,
                                BOUNDS, steps=300, pairs=pairs, start_from=vsa_plan)
    assert vsa_plan.duration == pytest.approx(T, rel=1e-3)


def test_pair_plan_holds_every_motors_bounds_densely_and_in_time(vsa_plan):
    v = vsa_plan.verification
    assert v.peaks["motor_torque"].shape == (4,)
    for q in ("motor_angle", "motor_velocity", "motor_torque", "elastic_deflection"):
        assert v.peak(q) <= 1 + vsa_plan.dense_tolerance
    sig = time_domain_signals(vsa_plan, rate=20000.0)
    for q, bound in BOUNDS.items():
        peak = np.abs(sig[q]).max() / bound
        # 20 kHz sampling and central differences of theta_dot for theta_ddot (O(dt^2)
        # ~ 1e-6 relative) but at the end samples (one-sided): 2e-3 on top of the contract
        assert peak <= 1 + vsa_plan.dense_tolerance + 2e-3, (q, peak)
    # every motor of the recomputation matches the plan's own sampled signals (the torque:
    # theta_ddot by differences, 5e-3 of the bound where the quartic's a3 has a kink)
    tr = vsa_plan.sample(20000.0)
    for q, tol in (("motor_angle", 1e-12), ("elastic_deflection", 1e-12),
                   ("motor_velocity", 1e-5), ("motor_torque", 1e-2)):
        np.testing.assert_allclose(tr.signals[q], sig[q], atol=tol * BOUNDS[q])


def test_motors_holding_each_other_at_rest_need_their_torque(case, vsa_robot):
    # at rest on the horizontal arm the link torque is 0, but each motor holds its spring
    # against the other's: k sinh(+-a p) (closed form), above a 0.15 N*m bound
    held = QBMOVE_K * np.sinh(QBMOVE_A * vsa_robot.springs[0].preset)
    assert held > 0.15
    p = ft.plan(vsa_robot, case.path, ft.Bounds(**{**BOUNDS, "motor_torque": 0.15}), "ed")
    assert p.status is ft.Status.INFEASIBLE
    inf = p.infeasibility
    assert inf.quantity == "motor_torque" and inf.joint in ("J1.m1", "J1.m2")
    assert abs(inf.value) == pytest.approx(held, rel=1e-12)


def test_simulated_pair_follows_its_plan_and_the_linear_plan_misses(case, vsa_robot, vsa_plan):
    # the Table II experiment on the pair: the plant has two motors per joint, each with its
    # own spring k sinh(a (theta_i - q)) on the link (simulation.py), not the planner's rows
    own = ft.simulate(vsa_plan)
    assert own.settled and own.duration == pytest.approx(vsa_plan.duration, abs=1e-3)
    assert not own.exceeded
    # the plan made for the linear springs, its motors commanded as the pair's at +- p
    linear = ft.plan(case.robot, case.path, ft.Bounds(**BOUNDS), "ed")
    missed = ft.simulate(linear, ft.SimulationOptions(springs=vsa_robot.springs))
    # measured 3.8e-6 rad against 6.3e-2 rad, the linear plan not settled 0.3 s after T
    assert missed.tracking_error > 1000 * own.tracking_error
    assert not missed.settled
    assert "motor_torque" in missed.exceeded


def test_energy_is_conserved_with_locked_pairs(vsa_robot):
    # motors held, no friction: link kinetic + gravity + both springs' energy per joint is
    # conserved (an independent check of the plant's two springs per joint)
    from flextopp.simulation import locked_motor_energy
    from tolerances import ENERGY_REL
    case = ft.load_case("qb-2dof-vertical")
    robot = case.robot.with_springs(vsa_robot.springs)
    plan = ft.plan(robot, case.path, ft.Bounds(**BOUNDS), "ed")
    res = ft.simulate(plan, ft.SimulationOptions(lock_motors=True, initial_link_offset=0.3,
                                                 settle=1.0))
    E = locked_motor_energy(plan, res)
    assert np.ptp(res.signals["q"][:, 0]) > 0.1          # it does move
    assert np.ptp(E) <= ENERGY_REL * np.abs(E).max()


def test_a_measured_state_gives_each_motor(case, vsa_robot, vsa_plan):
    # a state measured mid-motion, one angle per motor: the same path state as the plan's
    # there (read back from the pair's common mode), and a preset off its value refused
    tr = vsa_plan.sample(1000.0)
    k = len(tr.t) // 3
    st = ft.RobotState(q=tr.q[k], q_dot=tr.signals["link_velocity"][k],
                       theta=tr.signals["motor_angle"][k],
                       theta_dot=tr.signals["motor_velocity"][k])
    from flextopp.transcription.boundary import path_state_from_robot
    ps = path_state_from_robot(vsa_robot, case.path, st)
    assert ps.s == pytest.approx(tr.s[k], abs=1e-9)
    assert ps.s_dot == pytest.approx(tr.s_dot[k], rel=1e-9)
    assert ps.s_ddot == pytest.approx(tr.s_ddot[k], rel=1e-7)
    off = ft.RobotState(q=st.q, q_dot=st.q_dot, theta=st.theta + np.array([0.05, 0, 0, 0]),
                        theta_dot=st.theta_dot)
    with pytest.raises(ft.InvalidInputError, match="motor angles differ") as err:
        path_state_from_robot(vsa_robot, case.path, off)
    assert err.value.joint == "J1"


def test_segments_and_figures_name_every_motor(tmp_path, case, vsa_robot):
    # a plan made of two legs samples its motors like a plan (columns, ROS names), and the
    # executed figure of a one-motor plan run on the pair draws the pair's motors
    mid = np.array([0.1, 0.1])
    legs = [ft.StraightPath(case.path.q_start, mid), ft.StraightPath(mid, case.path.q_end)]
    seg = ft.plan_segments(vsa_robot, legs, ft.Bounds(**BOUNDS), "ed", junctions="pass")
    tr = seg.sample(200.0)
    cols = tr.columns()
    assert {"theta_1_m1", "theta_1_m2", "tau_m_2_m2", "k_link_1"} <= set(cols)
    f = tmp_path / "seg.yaml"
    tr.to_joint_trajectory_yaml(f)
    import yaml
    assert yaml.safe_load(f.read_text())["joint_names"] == ["J1_motor1", "J1_motor2",
                                                             "J2_motor1", "J2_motor2"]
    from flextopp.io.plots import plot_executed
    linear = ft.plan(case.robot, case.path, ft.Bounds(**BOUNDS), "ed")
    run = ft.simulate(linear, ft.SimulationOptions(springs=vsa_robot.springs, settle=0.05))
    assert list(run.motor_joints) == [0, 0, 1, 1]
    png = tmp_path / "exec.png"
    plot_executed(linear, run.signals, run.t, png, executed_joints=run.motor_joints)
    assert png.stat().st_size > 10_000
