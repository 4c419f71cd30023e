"""Re-planning from a measured state (flextopp.replan, simulate(replan_rate=...)): the rest of
an optimal motion is optimal for the rest of the path (Bellman), a measured state on the
plan projects to the plan's own path state, and the simulator splices the re-plans'
references and follows them."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import flextopp as ft
from flextopp.replanning import replan


@pytest.fixture(scope="module")
def case():
    return ft.load_case("qb-2dof")


@pytest.fixture(scope="module")
def base(case):
    return ft.plan(case.robot, case.path, case.bounds, "ed")


def _measured(p, t):
    tr = p.at_time(np.array([t]))
    sig = tr.signals
    return ft.RobotState(q=tr.q[0], q_dot=sig["link_velocity"][0],
                         theta=sig["motor_angle"][0], theta_dot=sig["motor_velocity"][0])


@pytest.mark.parametrize("t", [0.1, 0.3])
def test_the_rest_of_an_optimal_motion_is_optimal(base, t):
    r = replan(base, _measured(base, t))
    assert r.status is ft.Status.OPTIMAL
    # Bellman: the rest of the motion is a feasible motion of the rest of the path, and the
    # whole is optimal: t + T_rest = T up to the two discretisations (measured -2.5e-5 and
    # -6.7e-5 relative at t = 0.1, 0.3; the plan's own error estimate is ~1e-4 relative)
    assert t + r.duration == pytest.approx(base.duration, rel=2e-4)
    assert r.span[0] == pytest.approx(float(base.state_at(t).s), abs=1e-9)


def test_a_measured_state_on_the_plan_projects_to_its_path_state(base):
    a = replan(base, _measured(base, 0.3))
    b = replan(base, base.state_at(0.3))
    # the same path state up to the projection's Newton (1e-12 in s) and fits
    assert a.duration == pytest.approx(b.duration, rel=1e-9)


def test_replan_errors_are_typed(case, base):
    v = ft.load_case("qb-2dof-vertical")
    # gravity needs more than 0.01 N*m at rest: infeasible before any solve, no trajectory
    infeasible = ft.plan(v.robot, v.path, ft.Bounds(**{**{k: getattr(v.bounds, k) for k in
                                                          ("link_velocity", "link_acceleration",
                                                           "motor_angle", "motor_velocity",
                                                           "elastic_deflection")},
                                                       "motor_torque": 0.01}), "ed")
    assert infeasible.b is None
    with pytest.raises(ft.InvalidInputError, match="trajectory"):
        replan(infeasible, base.state_at(0.2))
    st = _measured(base, 0.3)
    off = ft.RobotState(q=st.q + 0.2, q_dot=st.q_dot, theta=st.theta, theta_dot=st.theta_dot)
    with pytest.raises(ft.InvalidInputError):
        replan(base, off)
    with pytest.raises(ft.InvalidInputError, match="replan_rate"):
        ft.simulate(base, ft.SimulationOptions(replan_rate=-5.0))


def test_the_simulator_follows_its_replans(base):
    r = ft.simulate(base, ft.SimulationOptions(replan_rate=20.0))
    # a re-plan every 50 ms while more than 100 ms of motion are left: 12 on a 0.72 s plan
    assert len(r.replan_seconds) == int(np.floor((base.duration - 0.1) / 0.05))
    assert r.replan_failures == 0
    assert r.settled
    # the executed link follows the spliced references of the plans in force (the exact
    # model: the same 1e-5 rad as open loop, 3e-6 there)
    assert r.tracking_error < 1e-4
    # the motion ends when the last re-plan does: its start time plus its T, which is the
    # original T up to the re-plans' discretisation
    assert r.planned_duration == pytest.approx(base.duration, rel=1e-3)


def test_the_command_line_simulates_with_replanning():
    out = subprocess.run([sys.executable, "-m", "flextopp", "simulate", "--robot", "qb-2dof",
                          "--method", "ed", "--replan", "20"], capture_output=True, text=True,
                         timeout=300)
    # exit 5 (an executed bound exceeded): each re-plan fixes s and its first three time
    # derivatives at its start, not the fourth, so the motor torque's feed-forward jumps at
    # every switch (by up to 4 % of its bound here) and the loop's answer peaks at 1.0047
    # (docs/method.md §12); 0 once it does not
    assert out.returncode in (0, 5), out.stderr
    assert "12 re-plans, latency median" in out.stdout
    if out.returncode == 5:
        assert "the executed motor_torque peaks at" in out.stderr
    assert "Traceback" not in out.stderr


def test_replan_is_the_function_after_its_module_is_imported():
    import flextopp.replanning  # noqa: F401  (what simulate(replan_rate=...) imports)
    assert callable(ft.replan) and ft.replan is replan


def test_a_replan_keeps_the_plans_extra_bounds_and_options(case):
    bounds = ft.Bounds(**{**{k: getattr(case.bounds, k) for k in
                             ("link_velocity", "link_acceleration", "motor_angle",
                              "motor_velocity", "motor_torque", "elastic_deflection")},
                          "link_jerk": 60.0})
    p = ft.plan(case.robot, case.path, bounds, "ed", extra=["link_jerk"],
                options=ft.PlanOptions(grid=100, solver="ipopt"))
    r = replan(p, p.state_at(0.2))
    assert ft.Quantity.LINK_JERK in r.constrained
    assert r.grid == 100 and r.solver == "ipopt"
    assert r.verification.peak("link_jerk") <= 1 + r.dense_tolerance
