"""A pair's stiffness preset along the path (docs/formulation.md §7.2, §7.3): a schedule p(s)
against the constant preset it restates, the banded solver against IPOPT on the same NLP,
the plan's motors recomputed in time from its s(t) alone (tests/oracles.py, the preset's
own spline and the closed-form inverse, nothing of the planner's E~ forms), the simulator
on the two-motor plant; and the planned preset: never slower than the presets it starts
from, its schedule replanned as given, and against an independent time-domain optimal
control with the presets as states."""

from __future__ import annotations

import numpy as np
import pytest

import flextopp as ft
from flextopp.model.pairs import AntagonisticPair, PresetSchedule
from flextopp.model.springs import QBMOVE_A, QBMOVE_K, SinhSpring

from oracles import time_domain_signals
from test_vsa import BOUNDS, presets


@pytest.fixture(scope="module")
def case():
    return ft.load_case("qb-2dof")


def _scheduled(robot, s, p_of_joint):
    law = SinhSpring(QBMOVE_K, QBMOVE_A)
    return robot.with_springs([AntagonisticPair.scheduled(law, s, p) for p in p_of_joint])


@pytest.fixture(scope="module")
def dip(case):
    """qb-2dof's arm with each joint's preset dipping by 0.1 rad in mid-path."""
    P = presets(case.robot.stiffness)
    return _scheduled(case.robot, [0.0, 0.5, 1.0], [[p, p - 0.1, p] for p in P])


@pytest.fixture(scope="module")
def dip_plan(case, dip):
    return ft.plan(dip, case.path, ft.Bounds(**BOUNDS), "ed")


#: the planned preset's tests at N = 60 (12 s instead of 17 s at 150; T 0.59572 against
#: 0.59386 s)
GRID = 60


@pytest.fixture(scope="module")
def planned(case):
    robot = ft.load_case("qbmove-2dof").robot
    opts = ft.PlanOptions(preset="planned", preset_bounds=(0.05, 0.8), grid=GRID)
    return robot, ft.plan(robot, case.path, ft.Bounds(**BOUNDS), "ed", options=opts)


def test_schedule_is_a_smooth_spline_through_its_points():
    sch = PresetSchedule((0.0, 0.3, 1.0), (0.5, 0.2, 0.6))
    np.testing.assert_allclose(sch(np.array([0.0, 0.3, 1.0])), [0.5, 0.2, 0.6], atol=1e-15)
    # (three points: the not-a-knot spline is the parabola through them)
    x = np.linspace(0, 1, 11)
    par = np.polyfit([0.0, 0.3, 1.0], [0.5, 0.2, 0.6], 2)
    np.testing.assert_allclose(sch(x), np.polyval(par, x), atol=1e-12)
    np.testing.assert_allclose(sch.jet(x, 2)[2], 2 * par[0], atol=1e-9)


@pytest.mark.parametrize("bad, field", [(dict(s=(0.0, 1.2), p=(0.5, 0.5)), "preset.s"),
                                        (dict(s=(0.0, 1.0), p=(0.5, -0.1)), "preset.p"),
                                        (dict(s=(0.0,), p=(0.5,)), "preset.s")])
def test_a_bad_schedule_is_a_typed_error(bad, field):
    with pytest.raises(ft.InvalidInputError) as e:
        PresetSchedule(**bad)
    assert field in e.value.field


def test_only_the_sinh_law_takes_a_schedule():
    from flextopp.model.springs import PolynomialSpring
    with pytest.raises(ft.InvalidInputError, match="sinh law"):
        AntagonisticPair.scheduled(PolynomialSpring((1.0, 0.0, 3.0)), [0, 1], [0.5, 0.4])


def test_a_flat_schedule_plans_as_the_constant_preset(case):
    # the same pair through another formulation: E~ = E / cosh(a p) with the law at p = 0
    # and the holding term sinh(a p) k cosh(a x~), against the closed law 2 k cosh(a p)
    # sinh(a x) of the constant preset: the same NLP, so T to the solver's tolerance
    P = presets(case.robot.stiffness)
    const = case.robot.with_springs([AntagonisticPair.qbmove(p) for p in P])
    flat = _scheduled(case.robot, [0.0, 1.0], [[p, p] for p in P])
    b = ft.Bounds(**BOUNDS)
    a, f = ft.plan(const, case.path, b, "ed"), ft.plan(flat, case.path, b, "ed")
    assert a.status is f.status is ft.Status.OPTIMAL
    assert f.duration == pytest.approx(a.duration, rel=1e-10)
    # the motions agree to the solver's tolerance (1e-9 relative in b): the torques to
    # 1e-7 N*m of their 1.5 N*m bound (measured 1.6e-9)
    np.testing.assert_allclose(f.sample(500.0).signals["motor_torque"],
                               a.sample(500.0).signals["motor_torque"], atol=1e-7)


def test_banded_and_ipopt_agree_on_a_schedule(case, dip, dip_plan):
    ip = ft.plan(dip, case.path, ft.Bounds(**BOUNDS), "ed",
                 options=ft.PlanOptions(solver="ipopt"))
    assert dip_plan.status is ip.status is ft.Status.OPTIMAL
    # (measured 7e-11: both solve the same rows to their tolerances)
    assert dip_plan.duration == pytest.approx(ip.duration, rel=1e-8)


def test_a_scheduled_plan_holds_every_motors_bounds_in_time(dip_plan):
    assert dip_plan.status is ft.Status.OPTIMAL
    sig = time_domain_signals(dip_plan, rate=20000.0)
    tr = dip_plan.sample(20000.0)
    # the preset is the table's parabola p - 0.4 s (1 - s) (three points: the not-a-knot
    # spline), least at s = 0.5 with p - 0.1 (the 20 kHz sample next to it is within
    # 0.4 ds^2 < 1e-8 of it), and the motors sit at theta_eq +- p(s)
    p0 = presets(ft.load_case("qb-2dof").robot.stiffness)[0]
    pre = tr.signals["preset"][:, 0]
    np.testing.assert_allclose(pre, p0 - 0.4 * tr.s * (1 - tr.s), atol=1e-12)
    assert pre.min() == pytest.approx(p0 - 0.1, abs=1e-8)
    th = tr.signals["motor_angle"]
    np.testing.assert_allclose(th[:, 0] - th[:, 1], 2 * tr.signals["preset"][:, 0], atol=1e-12)
    for q, bound in BOUNDS.items():
        # 20 kHz and central differences of theta_dot for theta_ddot (O(dt^2)) but at the
        # end samples (one-sided): 2e-3 on top of the contract, as for a constant preset
        assert np.abs(sig[q]).max() / bound <= 1 + dip_plan.dense_tolerance + 2e-3, q
    # every motor's signal equals the recomputation: the angles exactly, the velocity with
    # the preset's own rate p'(s) s_dot, the torque with theta_ddot by differences (5e-3 of
    # the bound where the quartic's a3 has a kink; measured 6.6e-3 N*m of 1.5)
    for q, tol in (("motor_angle", 1e-12), ("elastic_deflection", 1e-12),
                   ("motor_velocity", 1e-5), ("motor_torque", 1e-2)):
        np.testing.assert_allclose(tr.signals[q], sig[q], atol=tol * BOUNDS[q])


def test_a_scheduled_plan_is_followed_on_the_two_motor_plant(dip_plan):
    # the simulator's plant: two motors per joint, each with its own spring k sinh(a x_i)
    # on the link (no schedule in it: the motors' references carry it)
    run = ft.simulate(dip_plan)
    assert run.settled and not run.exceeded
    # the exact model with a 30 Hz PD loop and 1 kHz references: 3e-6 rad for the
    # constant pair (test_vsa), 1e-4 leaves room for the preset's moving motors
    assert run.tracking_error < 1e-4


def test_a_case_file_takes_a_schedule_and_a_planned_preset(tmp_path):
    from flextopp.app.casefile import load_case_file
    f = tmp_path / "c.toml"
    f.write_text('[robot]\nbuiltin = "qbmove-2dof"\n[robot.spring]\nlaw = "vsa"\n'
                 'k = 0.0019\na = 8.9992\npreset = {s = [0, 0.5, 1], p = [0.5, 0.4, 0.5]}\n'
                 '[plan]\npreset = "planned"\npreset_bounds = [0.05, 0.8]\npreset_rate = 2.0\n')
    c = load_case_file(f)
    assert c.robot.springs[1].schedule == PresetSchedule((0.0, 0.5, 1.0), (0.5, 0.4, 0.5))
    assert (c.options.preset, c.options.preset_bounds, c.options.preset_rate) == \
        ("planned", (0.05, 0.8), 2.0)
    f.write_text('[robot]\nbuiltin = "qbmove-2dof"\n[robot.spring]\nlaw = "vsa"\n'
                 'k = 0.0019\na = 8.9992\npreset = {s = [0, 1], q = [0.5, 0.4]}\n')
    with pytest.raises(ft.InvalidInputError, match="preset"):
        load_case_file(f)


def test_a_planned_preset_needs_pairs_and_rest(case):
    opts = ft.PlanOptions(preset="planned", preset_bounds=(0.05, 0.8))
    with pytest.raises(ft.InvalidInputError, match="sinh pair") as e:
        ft.plan(case.robot, case.path, ft.Bounds(**BOUNDS), "ed", options=opts)
    assert e.value.joint == "J1"
    with pytest.raises(ft.InvalidInputError, match="rest"):
        ft.plan(ft.load_case("qbmove-2dof").robot, case.path, ft.Bounds(**BOUNDS), "ed",
                options=opts, start=ft.PathState(s_dot=0.2))


def test_the_planned_preset_is_never_slower_and_replans_as_given(case, planned):
    robot, pl = planned
    assert pl.status is ft.Status.OPTIMAL
    fixed = ft.plan(robot, case.path, ft.Bounds(**BOUNDS), "ed",
                    options=ft.PlanOptions(grid=GRID))
    # the robot's own presets are a feasible point of the planned problem (measured
    # 0.7400 -> 0.5979 s), and so is the best of the common constant presets tried
    assert pl.duration < fixed.duration
    assert "fastest of the constant presets" in pl.message
    sch = [s.schedule for s in pl.robot.springs]
    assert all(s is not None for s in sch)
    assert all(0.05 - 1e-12 <= min(s.p) and max(s.p) <= 0.8 + 1e-12 for s in sch)
    # the plan is that of its schedule, verified densely as any: planned again from the
    # schedule alone it is the same T
    again = ft.plan(pl.robot, case.path, ft.Bounds(**BOUNDS), "ed",
                    options=ft.PlanOptions(grid=GRID))
    assert again.duration == pytest.approx(pl.duration, rel=1e-12)
    for q in ("motor_angle", "motor_velocity", "motor_torque", "elastic_deflection"):
        assert pl.verification.peak(q) <= 1 + pl.dense_tolerance


@pytest.mark.slow
def test_a_planned_preset_holds_its_rate_bound(case):
    robot = ft.load_case("qbmove-2dof").robot
    rate = 0.2
    opts = ft.PlanOptions(preset="planned", preset_bounds=(0.05, 0.8), preset_rate=rate,
                          grid=GRID)
    pl = ft.plan(robot, case.path, ft.Bounds(**BOUNDS), "ed", options=opts)
    assert pl.status is ft.Status.OPTIMAL
    # planned (not the fallback to constant presets, whose rate is 0)
    assert all(s.schedule is not None for s in pl.robot.springs)
    assert "preset planned with the motion" in pl.message
    tr = pl.sample(5000.0)
    pdot = np.gradient(tr.signals["preset"], tr.t, axis=0)
    # measured at N = 60: 0.330 rad/s on joint 2 without the bound, 0.199998 with it (T
    # 0.5957 -> 0.6001 s).  The plan of the schedule keeps the bound as its constraint
    # preset_rate (verified densely to the contract); the 5 kHz differences of the sampled
    # preset (O(dt^2) ~ 1e-7 relative) on top
    assert pl.verification.peak("preset_rate") <= 1 + pl.dense_tolerance
    assert rate * 0.95 < np.abs(pdot).max() <= rate * (1 + pl.dense_tolerance + 1e-4)


@pytest.mark.slow
def test_planned_preset_against_time_domain_optimal_control(case):
    # an independent discretisation: piecewise constant snap of s(t) and piecewise constant
    # third derivative of each preset p_j(t) (states p, p_dot, p_ddot, free ends), every
    # motor's rows from CasADi's own derivatives of theta = q + asinh(tau / (2 k
    # cosh(a p))) / a +- p, started from the plan.  Measured: the plan at N = 300
    # 0.593268 s (its accuracy estimate 2.0e-4 s); the OCP 0.592912, 0.592790, 0.592720 s
    # at 200, 300, 400 steps (+0.060 %, +0.081 %, +0.092 %; the same from the 16-interval
    # preset's plan: one optimum).  The OCP still falls with its step: its bounds hold at
    # its nodes only and its p_dddot is free (between nodes its motor velocity exceeds the
    # bound by 0.66 % at 400 steps; with rows at the midpoints too it is 0.59277 s).  1e-3
    # is the target
    from oracles import elastic_time_domain_ocp
    robot = ft.load_case("qbmove-2dof").robot
    opts = ft.PlanOptions(preset="planned", preset_bounds=(0.05, 0.8), grid=300)
    pl = ft.plan(robot, case.path, ft.Bounds(**BOUNDS), "ed", options=opts)
    assert pl.status is ft.Status.OPTIMAL
    pairs = [(s.spring.gain, s.spring.rate, s.preset) for s in pl.robot.springs]
    T = elastic_time_domain_ocp(case.path.q_start, case.path.q_end, robot.stiffness,
                                robot.motor_inertia, 0.0, BOUNDS, steps=400, pairs=pairs,
                                planned=(0.05, 0.8), start_from=pl)
    assert pl.duration == pytest.approx(T, rel=1e-3)


@pytest.mark.slow
def test_the_command_line_plans_the_preset(tmp_path):
    import json
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "flextopp", "plan", "--robot", "qbmove-2dof",
                          "--method", "ed", "--preset", "planned", "--grid", str(GRID),
                          "--json", "--out", str(tmp_path / "p.csv")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["status"] == "optimal" and "preset planned with the motion" in d["message"]
    head = (tmp_path / "p.csv").read_text().splitlines()[0]
    assert "preset:J1 [rad]" in head and "theta:J2.m2 [rad]" in head
    bad = subprocess.run([sys.executable, "-m", "flextopp", "plan", "--robot", "qb-2dof",
                          "--method", "ed", "--preset", "planned"],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "sinh pair" in bad.stderr and "Traceback" not in bad.stderr
