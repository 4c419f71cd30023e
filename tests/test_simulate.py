"""Simulated execution: against the plan (perfect model), against physics (energy), and the
paper's Table II shape."""

import numpy as np
import pytest

import flextopp as ft

from flextopp.errors import InvalidInputError
from flextopp.simulation import SimulationOptions, locked_motor_energy, simulate
from tolerances import ENERGY_REL, PEAK

#: perfect model: references are sampled at 1 kHz and interpolated linearly (error
#: dt^2/8 * max|theta''| ~ 2e-5 rad), the plant is integrated by RK4 at 10 kHz
TRACK_PERFECT = 1e-4


@pytest.fixture(scope="module")
def executed():
    from conftest import planned
    return {m: (planned("qb-2dof", m), simulate(planned("qb-2dof", m)))
            for m in ("r", "ic", "ed")}


def test_perfect_model_reproduces_the_plan(executed):
    plan, res = executed["ed"]
    assert res.tracking_error < TRACK_PERFECT
    # settled within SETTLE_TOL by the planned end: the executed duration is the planned one
    assert res.duration == pytest.approx(plan.duration, abs=1e-12)
    # executed peaks are read at 1 kHz, the plan's on 10 points per grid interval; the PD
    # corrects ~1e-5 rad errors with kp ~ 820 N m/rad, i.e. ~1e-2 N m = 3e-3 of the bound
    for key in ("motor_angle", "motor_velocity", "motor_torque"):
        assert res.peaks[key] == pytest.approx(plan.verification.peak(key), abs=5e-3)


def test_table_ii_shape(executed):
    r, ic, ed = (executed[m][1] for m in ("r", "ic", "ed"))
    assert r.peaks["motor_velocity"] > 2 and r.peaks["motor_torque"] > 2
    for res in (ic, ed):
        assert res.peaks["motor_velocity"] <= PEAK and res.peaks["motor_torque"] <= PEAK
    assert ed.duration < ic.duration


def test_energy_is_conserved_with_locked_motors():
    from conftest import planned
    plan = planned("qb-2dof-vertical", "ed")
    res = simulate(plan, SimulationOptions(lock_motors=True, initial_link_offset=0.3,
                                           settle=1.0))
    E = locked_motor_energy(plan, res)
    assert np.ptp(res.signals["q"][:, 0]) > 0.1          # it does move
    assert np.ptp(E) <= ENERGY_REL * np.abs(E).max()


def test_friction_and_mismatch_degrade_tracking(executed):
    plan, perfect = executed["ed"]
    fr = simulate(plan, SimulationOptions(viscous_friction=0.01, coulomb_friction=0.02))
    mis = simulate(plan, SimulationOptions(stiffness_error=0.1, inertia_error=0.1))
    assert fr.tracking_error > 10 * perfect.tracking_error
    assert mis.tracking_error > 10 * perfect.tracking_error
    # saturation caps the commanded torque
    sat = simulate(executed["r"][0], SimulationOptions(torque_limit=6.0))
    assert np.abs(sat.signals["motor_torque"]).max() <= 6.0


@pytest.mark.parametrize("kw", [dict(control_rate=0.0), dict(substeps=0),
                                dict(stiffness_error=-1.0), dict(viscous_friction=-1.0)])
def test_bad_options(executed, kw):
    with pytest.raises(InvalidInputError, match="simulation"):
        simulate(executed["ed"][0], SimulationOptions(**kw))


def test_a_start_in_motion_is_executed_from_that_state(get_case):
    # the plant starts in the plan's start state (link and motor velocities of the reference
    # at t = 0), so a start in motion tracks as well as rest does: error 2.8e-6 rad measured
    # (3e-6 from rest); a start from standstill instead leaves 0.2 rad
    c = get_case("qb-2dof")
    p = ft.plan(c.robot, c.path, c.bounds, "ed", start=ft.PathState(1.5))
    assert p.status is ft.Status.OPTIMAL
    r = simulate(p)
    assert r.tracking_error < 1e-4
    with pytest.raises(InvalidInputError, match="plan.end"):
        simulate(ft.plan(c.robot, c.path, c.bounds, "r", end=ft.PathState(0.5)))
