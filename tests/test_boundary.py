"""Boundary states in motion (start and end speed, and s_ddot, s_dddot where the bounds need
them) against independent optima: toppra's boundary velocities (R), Ruckig's current and
target velocity and acceleration (jerk-limited), the time-domain optimal control of
tests/oracles.py from a non-zero initial state (ED); re-planning from a sampled state; the
measured robot state; typed errors and infeasible states."""

import numpy as np
import pytest

import flextopp as ft
from flextopp.transcription.boundary import path_state_from_robot
from oracles import elastic_time_domain_ocp, toppra_r
from tolerances import PEAK, T_REL, T_REL_SAME_PROBLEM

ED_BOUNDS = dict(link_velocity=6.0, link_acceleration=50.0, motor_angle=1.75,
                 motor_velocity=3.0, motor_torque=3.0, elastic_deflection=np.pi)


@pytest.mark.parametrize("name", ["qb-2dof-vertical", "panda-sea"])
def test_r_moving_ends_match_toppra(get_case, name):
    c = get_case(name)
    sd0, sd1 = 1.0, 0.8
    # toppra with its own boundary velocities sd_start, sd_end on the same path and bounds;
    # at 2000 intervals it is within ~1e-4 of its limit (first order in its grid): T_REL
    # (5e-4) is within the 0.1 % (measured 7.8e-5 and 2.4e-5)
    ref = toppra_r(c.robot, c.path, c.bounds, 2000, sd_start=sd0, sd_end=sd1)
    p = ft.plan(c.robot, c.path, c.bounds, "r", start=ft.PathState(sd0),
                end=ft.PathState(sd1))
    assert p.status is ft.Status.OPTIMAL
    assert abs(p.duration - ref) <= T_REL * ref, (p.duration, ref)
    # and the plan starts and ends at those speeds (equality rows, relaxed by 1e-8)
    tr = p.sample(1000.0)
    assert tr.s_dot[0] == pytest.approx(sd0, rel=1e-7)
    assert tr.s_dot[-1] == pytest.approx(sd1, rel=1e-7)


@pytest.mark.parametrize("v0,a0,v1,a1", [(2.0, 10.0, 0.0, 0.0), (2.0, -10.0, 1.0, 5.0),
                                         (4.0, 20.0, 3.0, 0.0)])
def test_jerk_limited_moving_ends_match_ruckig(get_case, v0, a0, v1, a1):
    """A straight path in one joint (the other held), link velocity, acceleration and jerk
    bounds: a 1-D jerk-limited move from (v0, a0) to (v1, a1), which Ruckig solves in closed
    form (its current and target velocity and acceleration)."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory
    c = get_case("qb-2dof")
    D = np.pi / 2
    path = ft.StraightPath(np.array([-np.pi / 4, 0.1]), np.array([np.pi / 4, 0.1]))
    inp = InputParameter(1)
    inp.current_position, inp.target_position = [-np.pi / 4], [np.pi / 4]
    inp.current_velocity, inp.current_acceleration = [v0], [a0]
    inp.target_velocity, inp.target_acceleration = [v1], [a1]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [6.0], [50.0], [400.0]
    traj = Trajectory(1)
    assert Ruckig(1).calculate(inp, traj) == Result.Working
    # Ruckig's motion never reverses here (else it is not a path-following motion)
    vel = np.array([traj.at_time(t)[1][0] for t in np.linspace(0, traj.duration, 500)])
    assert vel.min() >= 0.0
    b = ft.Bounds(link_velocity=ft.Bound.symmetric(6.0),
                  link_acceleration=ft.Bound.symmetric(50.0),
                  link_jerk=ft.Bound.symmetric(400.0))
    # p = 3 (jerk): s_dot and s_ddot are fixed at a moving end
    p = ft.plan(c.robot, path, b, "bounds", start=ft.PathState(v0 / D, a0 / D),
                end=ft.PathState(v1 / D, a1 / D))
    assert p.status is ft.Status.OPTIMAL
    # T_REL: the discretisation error at N = 150 (measured 3.4e-5 .. 5.8e-5 here)
    assert abs(p.duration - traj.duration) <= T_REL * traj.duration, (p.duration,
                                                                       traj.duration)
    tr = p.sample(1000.0)
    # the start's equality rows hold to the solvers' bound relaxation (1e-8 of their
    # scale): measured 4.9e-9 (velocity) and 9.9e-9 (acceleration) relative; 1e-7 and 1e-6
    # leave margin, while a state missed by a grid interval is off by >= 1e-3
    assert tr.signals["link_velocity"][0, 0] == pytest.approx(v0, rel=1e-7)
    assert tr.signals["link_acceleration"][0, 0] == pytest.approx(a0, rel=1e-6)


@pytest.mark.parametrize("name,gy,x0", [("qb-2dof", 0.0, (0.0, 0.5, 1.0, 0.0)),
                                        ("qb-2dof-vertical", -9.81, (0.0, 1.2, -2.0, 5.0))])
@pytest.mark.slow      # (15-20 s on qb-2dof: the OCP's IPOPT from its own start)
def test_ed_moving_start_matches_time_domain_ocp(get_case, name, gy, x0):
    c = get_case(name)
    ref = elastic_time_domain_ocp(c.path.q_start, c.path.q_end, c.robot.stiffness,
                                  c.robot.motor_inertia, gy, ED_BOUNDS, steps=200,
                                  T_guess=1.0, x0=x0)
    p = ft.plan(c.robot, c.path, c.bounds, "ed", start=ft.PathState(*x0[1:]))
    assert p.status is ft.Status.OPTIMAL
    # the OCP at 200 steps is itself 2-3e-4 above its limit, the plan's error at N = 150
    # is of the same order (T_REL's reason; measured 1.1e-4 and -3.7e-5)
    assert abs(p.duration - ref) <= T_REL * ref, (p.duration, ref)
    st = p.state_at(0.0)
    # the start's equality rows hold to the solvers' row relaxation (1e-8 of the row's
    # scale); state_at recomputes the state from b(u): 1e-6 leaves a factor of 100
    np.testing.assert_allclose(st.derivatives(), x0[1:], rtol=1e-6, atol=1e-6)


def test_moving_end_keeps_second_order_accuracy(get_case):
    """An end in motion must not lose the rest re-timing's accuracy: T at N = 150 within
    0.3 % of N = 600, and the grid differences shrink by about 4 per doubling."""
    c = get_case("qb-2dof")
    T = [ft.plan(c.robot, c.path, c.bounds, "ed", start=ft.PathState(0.5),
                 options=ft.PlanOptions(grid=N, accuracy=False)).duration
         for N in (150, 300, 600)]
    assert abs(T[0] - T[2]) <= 3e-3 * T[2]      # the 0.3 % (measured 2.6e-4)
    # second order: ratio 4 in the limit; measured 3.8 (a plain order-1 contact at the
    # moving end gave 1.1 here: first order, the near-rest start unresolved)
    assert (T[0] - T[1]) / (T[1] - T[2]) > 2.5


def test_replan_from_a_sampled_state_continues_the_motion(get_case, get_plan):
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ed")
    t = 0.3
    st = p.state_at(t)
    assert 0.0 < st.s < 1.0 and st.s_dot > 0
    p2 = ft.plan(c.robot, c.path, c.bounds, "ed", start=st)
    assert p2.status is ft.Status.OPTIMAL and p2.span == (st.s, 1.0)
    a, b = p.sample(1000.0), p2.sample(1000.0)
    k = int(round(t * 1000))
    assert a.t[k] == pytest.approx(t, abs=1e-12)
    np.testing.assert_allclose(b.q[0], a.q[k], atol=1e-9)
    # continuous in every signal of order below p = 4 (the motor torque contains the snap,
    # free at a boundary state as at rest); 1e-6 of the bound: the equality rows hold to
    # 1e-8, state_at inverts t(u) to round-off
    for key, bound in (("link_velocity", 6.0), ("link_acceleration", 50.0),
                       ("link_jerk", 400.0), ("motor_angle", 1.75), ("motor_velocity", 3.0),
                       ("elastic_deflection", np.pi)):
        np.testing.assert_allclose(b.signals[key][0], a.signals[key][k], atol=1e-6 * bound,
                                   err_msg=key)
    # the motor velocity is on its bound at t: the re-plan accepts it (BOUNDARY_TOLERANCE)
    assert a.signals["motor_velocity"][k].max() > 0.999 * 3.0
    # principle of optimality: the rest of an optimal motion is optimal, so the first part
    # plus the re-plan take T up to the two discretisation errors (3e-4 each at N = 150;
    # measured -6.3e-5)
    assert abs(t + p2.duration - p.duration) <= 2 * T_REL * p.duration
    # state_at in the re-plan's own span maps back to the original path coordinate
    assert p2.state_at(0.0).s == pytest.approx(st.s, abs=1e-12)
    assert p2.state_at(p2.duration).s == pytest.approx(1.0, abs=1e-12)


def test_measured_robot_state_converts_to_the_path_state(get_case, get_plan):
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ed")
    a = p.sample(1000.0)
    k = 300
    rs = ft.RobotState(a.q[k], a.signals["link_velocity"][k], a.signals["motor_angle"][k],
                       a.signals["motor_velocity"][k])
    got = path_state_from_robot(c.robot, c.path, rs)
    ref = p.state_at(a.t[k])
    # the conversion inverts the signal formulas with fresh projected dynamics (~1e-10)
    assert got.s == pytest.approx(ref.s, abs=1e-9)
    np.testing.assert_allclose(got.derivatives(), ref.derivatives(), rtol=1e-6)
    p2 = ft.plan(c.robot, c.path, c.bounds, "ed", start=rs)
    assert p2.status is ft.Status.OPTIMAL and p2.span[0] == pytest.approx(ref.s, abs=1e-9)
    # off the path, or springs not loaded as the model says: typed errors naming the field
    with pytest.raises(ft.InvalidInputError) as e:
        path_state_from_robot(c.robot, c.path, ft.RobotState(a.q[k] + [0.0, 0.01], rs.q_dot,
                                                             rs.theta, rs.theta_dot))
    assert e.value.field == "start.q" and "not on the path" in str(e.value)
    with pytest.raises(ft.InvalidInputError) as e:
        path_state_from_robot(c.robot, c.path, ft.RobotState(rs.q, rs.q_dot,
                                                             rs.theta + [0.01, 0.0],
                                                             rs.theta_dot))
    assert e.value.field == "start.theta" and e.value.joint in c.robot.joint_names
    with pytest.raises(ft.InvalidInputError) as e:
        path_state_from_robot(c.robot, c.path, ft.RobotState(rs.q, rs.q_dot + [0.5, 0.0],
                                                             rs.theta, rs.theta_dot))
    assert e.value.field == "start.q_dot"


def test_boundary_state_outside_a_bound_is_infeasible_before_solving(get_case):
    c = get_case("qb-2dof")
    # s_dot = 2: the motor velocity (1 + K^-1 tau_e') pi/2 s_dot exceeds 3 rad/s at once
    p = ft.plan(c.robot, c.path, c.bounds, "ed", start=ft.PathState(2.0))
    assert p.status is ft.Status.INFEASIBLE and p.solver == "none"
    inf = p.infeasibility
    assert inf.quantity == "motor_velocity" and inf.s == 0.0 and inf.violated
    assert "start state" in inf.reason
    # the same at the end
    p = ft.plan(c.robot, c.path, c.bounds, "ed", end=ft.PathState(2.0))
    assert p.status is ft.Status.INFEASIBLE and p.infeasibility.s == 1.0
    assert "end state" in p.infeasibility.reason


def test_too_fast_to_stop_is_infeasible_not_a_failure(get_case):
    """5.9 rad/s on a 0.2 rad path with 50 rad/s^2: stopping takes v^2 / 2a = 0.35 rad."""
    c = get_case("qb-2dof")
    b = ft.Bounds(link_velocity=ft.Bound.symmetric(6.0),
                  link_acceleration=ft.Bound.symmetric(50.0))
    path = ft.StraightPath(np.array([-0.1, -0.1]), np.array([0.1, 0.1]))
    p = ft.plan(c.robot, path, b, "r", start=ft.PathState(5.9 / 0.2))
    assert p.status is ft.Status.INFEASIBLE
    assert "start state" in p.infeasibility.reason


def test_invalid_boundary_states_are_typed_errors(get_case):
    c = get_case("qb-2dof")
    for st, field in ((ft.PathState(-1.0), "start.s_dot"),
                      (ft.PathState(float("nan")), "start.s_dot"),
                      (ft.PathState(0.0, 1.0), "start.s_ddot"),
                      (ft.PathState(1.0, s=1.5), "start.s")):
        with pytest.raises(ft.InvalidInputError) as e:
            ft.plan(c.robot, c.path, c.bounds, "ed", start=st)
        assert e.value.field == field, (st, e.value)
    with pytest.raises(ft.InvalidInputError) as e:
        ft.plan(c.robot, c.path, c.bounds, "ed", end=(1.0, 0.0, 0.0))
    assert e.value.field == "end"
    p = ft.plan(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=20,
                                                                       accuracy=False))
    for t in (-0.1, p.duration + 0.1, float("nan")):
        with pytest.raises(ft.InvalidInputError):
            p.state_at(t)


def test_rest_states_give_the_rest_to_rest_plan(get_case, get_plan):
    # PathState() is rest: the same transcription, bit for bit the same T
    c = get_case("qb-2dof")
    p = ft.plan(c.robot, c.path, c.bounds, "ed", start=ft.PathState(), end=ft.PathState())
    assert p.duration == get_plan("qb-2dof", "ed").duration


CASE = """[robot]
builtin = "qb-2dof"
[plan]
method = "r"
grid = 60
accuracy = false
{extra}
"""


def test_case_file_start_and_end_tables_and_cli_flags(tmp_path, capsys):
    import json
    from flextopp.app.casefile import load_case_text
    from flextopp.app.cli import EXIT_INVALID, main
    c = load_case_text(CASE.format(extra="[start]\ns_dot = 1.0\n[end]\ns_dot = 0.8\n"
                                         "s_ddot = -2"))
    assert c.start == ft.PathState(1.0) and c.end == ft.PathState(0.8, -2.0)
    f = tmp_path / "case.toml"
    f.write_text(CASE.format(extra="[start]\ns_dot = 1.0"))
    assert main(["plan", str(f), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    # the same plan through the library (the CLI passes the state on)
    p = ft.plan(c.robot, c.path, c.bounds, "r", start=ft.PathState(1.0),
                options=ft.PlanOptions(grid=60, accuracy=False))
    assert d["duration"] == pytest.approx(p.duration, rel=1e-12)
    # --end-speed adds to the file's states; --start-speed overrides
    assert main(["plan", str(f), "--json", "--start-speed", "0.5", "--end-speed", "0.5"]) == 0
    d2 = json.loads(capsys.readouterr().out)
    p2 = ft.plan(c.robot, c.path, c.bounds, "r", start=ft.PathState(0.5),
                 end=ft.PathState(0.5), options=ft.PlanOptions(grid=60, accuracy=False))
    assert d2["duration"] == pytest.approx(p2.duration, rel=1e-12)
    # errors name the key and the line (schema) or the flag
    for extra, key in (("[start]\ns_dot = -0.5", "start.s_dot (line 8)"),
                       ("[end]\ns_speed = 1.0", "end.s_speed (line 8)"),
                       ("[end]\ns_ddot = 1.0", "end.s_ddot")):
        f.write_text(CASE.format(extra=extra))
        assert main(["plan", str(f)]) == EXIT_INVALID
        assert key in capsys.readouterr().err, extra
    f.write_text(CASE.format(extra=""))
    assert main(["plan", str(f), "--start-speed", "nan"]) == EXIT_INVALID
    assert "--start-speed" in capsys.readouterr().err


def test_every_solver_gets_the_boundary_rows(get_case):
    # the boundary state is canonical rows only: IPOPT solves the same NLP as the banded
    # solver (their agreement on the reference cases is <= 1e-6, docs/method.md §9;
    # measured 3e-10 here)
    c = get_case("qb-2dof")
    st = ft.PathState(0.5, 1.0)
    o = ft.PlanOptions(grid=60, accuracy=False)
    pb = ft.plan(c.robot, c.path, c.bounds, "ed", start=st, options=o)
    pi = ft.plan(c.robot, c.path, c.bounds, "ed", start=st,
                 options=ft.PlanOptions(grid=60, accuracy=False, solver="ipopt"))
    assert pb.solver == "banded" and pi.solver == "ipopt"
    assert abs(pb.duration - pi.duration) <= 1e-6 * pb.duration
    assert pi.state_at(0.0).s_ddot == pytest.approx(1.0, rel=1e-6)


def test_free_state_intervals_that_do_not_meet_are_named():
    """At an end in motion of an ED problem b~, a1, a2 are fixed and a3 is free: two rows
    linear in a3 whose intervals are disjoint make the state infeasible (synthetic rows:
    a3 b~ in [-1, 1] for joint 0 and 5 + a3 b~ in [-1, 1] for joint 1)."""
    from flextopp.core.constraints import CanonicalConstraint
    from flextopp.core.monomials import INDEX
    from flextopp.core.quantities import LinearForm, Quantity
    from flextopp.transcription.boundary import BOUNDARY_TOLERANCE, end_state_violation
    path = ft.EndClusteredPath(ft.StraightPath([0.0, 0.0], [1.0, 1.0]), 4, start_poly=(0.1,))
    C = np.zeros((3, 2, 11))
    C[0, :, INDEX["a3*b"]] = 1.0
    C[0, 1, INDEX["1"]] = 5.0
    row = CanonicalConstraint(LinearForm(Quantity.MOTOR_TORQUE, False, C),
                              np.full((3, 2), -1.0), np.full((3, 2), 1.0))
    st = ft.PathState(0.5)
    bad = end_state_violation([row], path, 0, "start", st)
    assert bad is not None and bad[1] == 1 and "no admissible a3" in bad[5]
    # the value of joint 1's row at the least a3 that joint 0 allows (a3 b~ = -1, less the
    # tolerance BOUNDARY_TOLERANCE of the half-width 1 that every bound gets): 4 - 1e-3
    assert bad[2] == pytest.approx(4.0 - BOUNDARY_TOLERANCE, rel=1e-9)
    C[0, 1, INDEX["1"]] = 1.5                  # now they meet at a3 b~ in [-1, -0.5]
    assert end_state_violation([row], path, 0, "start", st) is None


def test_replan_from_a_state_without_slack_is_planned_on_the_remainder(get_case, get_plan):
    """qb-2dof IC at t = 0.272 s: the jerk is braked at the snap bound so that the
    acceleration just reaches its bound; the only continuation is the plan's own, which a
    fresh transcription meets only to its discretisation error (phase 1 ended 2.8e-3 short;
    it was then solved with the bounds widened by NO_SLACK).  The state carries its plan's
    motion, which meets the bounds: the re-plan runs on that plan's remainder (its re-timing
    and nodes), on which the plan's continuation is feasible, under the exact bounds."""
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ic")
    t = 0.272
    p2 = ft.plan(c.robot, c.path, c.bounds, "ic", start=p.state_at(t),
                 options=ft.PlanOptions(accuracy=False))
    assert p2.status is ft.Status.OPTIMAL and "remainder" in p2.message
    assert "widened" not in p2.message
    assert p2.verification.worst_constrained[1] <= PEAK     # the exact bounds, checked densely
    # principle of optimality, as above (measured -4.5e-10: the plan's own continuation);
    # both solves at the solver's tolerance (T_REL_SAME_PROBLEM's reason)
    assert "acceptable" not in p.message + p2.message
    assert abs(t + p2.duration - p.duration) <= T_REL_SAME_PROBLEM * p.duration


def test_replan_reports_its_verification_in_s_of_the_path_given(get_case, get_plan):
    # a re-plan from s0 > 0 is verified on its part; where peaks and active ranges lie is
    # reported in s of the path given (they were in the part's coordinate), the same as a
    # fresh verification of the returned plan, which reads its span
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ed")
    st = p.state_at(0.4)
    a = ft.plan(c.robot, c.path, c.bounds, "ed", start=st,
                options=ft.PlanOptions(accuracy=False))
    assert a.status is ft.Status.OPTIMAL and a.span[0] == st.s > 0.5
    again = a.verify()
    # s0 + L s computed in two places, and the plan's own check reads its plan's dense
    # dynamics rescaled after the first intervals where the fresh one projects them again
    # (the same points; the dynamics' differences of ~1e-9 relative move a located peak by
    # ~1e-14 in s, 4.4e-15 measured): atol 1e-10 on s <= 1
    for k, w in a.verification.where_s.items():
        np.testing.assert_allclose(w, again.where_s[k], rtol=0, atol=1e-10, err_msg=k)
        assert np.all(w >= st.s)
    # the same points and values: the ranges equal, up to the round-off of the two maps
    for k, runs in a.verification.active.items():
        assert [len(r) for r in runs] == [len(r) for r in again.active[k]], k
        for r1, r2 in zip(runs, again.active[k]):
            np.testing.assert_allclose(np.array(r1, float).ravel(),
                                       np.array(r2, float).ravel(), rtol=0, atol=1e-10)


def test_remainder_problem_rows_come_from_its_own_path(get_case, get_plan):
    # the remainder transcription has its own re-timing and points: the dynamics it keeps
    # for refinements and widenings are projected there (they once were the fresh
    # transcription's, 61 points against its 25 on qb-2dof IC at N = 12), and its widened
    # rows equal rows built from scratch at its points (the same arithmetic: exact)
    from flextopp.transcription import transcribe
    from flextopp.transcription.problem import remainder_problem
    from flextopp.transcription.problem import _canonical
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ic")
    tr = transcribe(c.robot, c.path, c.bounds, "ic", start=p.state_at(0.272),
                    options=ft.PlanOptions(grid=12))
    rem = remainder_problem(tr)
    assert rem is not None
    rtr = rem[0]
    assert rtr.pd is not None and np.array_equal(rtr.pd.s, rtr.u)
    wide = rtr.relaxed(2e-3)
    fresh = _canonical(rtr.robot, rtr.path, wide.constraints, rtr.u, rtr.start, rtr.end)
    for a, b in zip(wide.canon, fresh):
        assert np.array_equal(a.form.coeffs, b.form.coeffs)
        assert np.array_equal(a.lower, b.lower) and np.array_equal(a.upper, b.upper)


def test_replan_on_the_braking_phase_starts_from_the_sampled_motion(get_case, get_plan):
    """qb-2dof ED at t = 0.62 s (s = 0.973, the motor running backwards to brake the links):
    from the constant guess phase 1 stopped 0.83 away from feasibility (IPOPT: infeasible); the
    state carries its plan's motion, whose remainder is the re-plan's start (on that plan's
    remainder: its re-timing and nodes)."""
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ed")
    t = 0.62
    st = p.state_at(t)
    assert st.origin is not None and st == ft.PathState(st.s_dot, st.s_ddot, st.s_dddot,
                                                        st.s)    # origin is not compared
    p2 = ft.plan(c.robot, c.path, c.bounds, "ed", start=st,
                 options=ft.PlanOptions(accuracy=False))
    assert p2.status is ft.Status.OPTIMAL
    # principle of optimality (measured -3.3e-5)
    assert abs(t + p2.duration - p.duration) <= 2 * T_REL * p.duration


def test_json_and_summary_report_the_boundary_states(get_case):
    import json
    c = get_case("qb-2dof")
    o = ft.PlanOptions(grid=40, accuracy=False)
    rest = ft.plan(c.robot, c.path, c.bounds, "ed", options=o)
    d = json.loads(rest.to_json())
    assert d["start"] is None and d["end"] is None and d["span"] == [0.0, 1.0]
    assert "start:" not in rest.summary()
    st = rest.state_at(0.3)
    p = ft.plan(c.robot, c.path, c.bounds, "ed", start=st, end=ft.PathState(), options=o)
    d = json.loads(p.to_json())
    # in the coordinate of the path given to plan: the state as state_at gave it (the plan
    # keeps it scaled to its sub-path; scaling back is exact up to one rounding each)
    assert d["span"] == [st.s, 1.0] and d["end"] is None
    assert d["start"]["s"] == st.s
    for k in ("s_dot", "s_ddot", "s_dddot"):
        assert d["start"][k] == pytest.approx(getattr(st, k), rel=1e-14), k
    assert f"start: s_dot = {st.s_dot:.6g}" in p.summary() and "end: rest" in p.summary()
    m = ft.plan(c.robot, c.path, c.bounds, "r", end=ft.PathState(0.8), options=o)
    d = json.loads(m.to_json())
    assert d["start"] is None and d["end"] == {"s": 1.0, "s_dot": 0.8, "s_ddot": 0.0,
                                                "s_dddot": 0.0}


def test_replan_on_a_subpath_with_the_parents_state(get_case, get_plan):
    """plan(SubPath(path, state.s), start=state), state from plan.state_at on the parent:
    the state's s is the sub-path's s0, so it is read as the parent's (not shifted again)."""
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ed")
    st = p.state_at(0.3)
    o = ft.PlanOptions(grid=60, accuracy=False)
    a = ft.plan(c.robot, c.path, c.bounds, "ed", start=st, options=o)
    remaining = ft.SubPath(c.path, st.s)
    b = ft.plan(c.robot, remaining, c.bounds, "ed", start=st, options=o)
    assert a.status is b.status is ft.Status.OPTIMAL
    assert a.span == (st.s, 1.0) and b.span == (0.0, 1.0)
    # the same sub-path, the same state in its coordinate: the same NLP, so T to round-off
    assert b.duration == pytest.approx(a.duration, rel=1e-12)
    ta, tb = a.sample(1000.0), b.sample(1000.0)
    np.testing.assert_allclose(tb.t, ta.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tb.q, ta.q, rtol=0, atol=1e-12)
    # the same NLP (T to 1e-12), sampled through two path coordinates (the sub-path's s
    # vs s0 + L s of the whole): measured identical; 1e-9 of each signal's scale allows
    # the round-off of the two coordinate maps, which the snap and motor torque amplify
    for k in ta.signals:
        np.testing.assert_allclose(tb.signals[k], ta.signals[k], rtol=1e-9,
                                   atol=1e-9 * np.abs(ta.signals[k]).max(), err_msg=k)
    # s of the samples: of the path given to plan() in each (the whole path for a, from the
    # state's s on; the sub-path for b, from 0), the same points (round-off)
    assert ta.s[0] == pytest.approx(st.s, abs=1e-12) and tb.s[0] == 0.0
    np.testing.assert_allclose(ta.s, st.s + (1.0 - st.s) * tb.s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ta.s_dot, (1.0 - st.s) * tb.s_dot, rtol=1e-12, atol=1e-12)
    # a state whose s is not the sub-path's s0 is of the sub-path's own coordinate, as before
    q = ft.plan(c.robot, remaining, c.bounds, "ed", options=o,
                start=ft.PathState(st.s_dot / (1 - st.s), s=0.5))
    assert q.span == (0.5, 1.0)


def test_replan_on_the_final_braking_phase_continues_the_plan(get_case, get_plan):
    """qb-2dof IC at t = 0.776 s (s = 0.93, braking at the snap and jerk bounds): the only
    continuation is the plan's own, which a new transcription met only approximately
    (infeasible, also with the bounds widened by NO_SLACK).  On the remainder of the plan
    (its re-timing and nodes after the state) that continuation is a point of the problem:
    the re-plan is optimal under the exact bounds."""
    c = get_case("qb-2dof")
    p = get_plan("qb-2dof", "ic")
    t = 0.776
    st = p.state_at(t)
    p2 = ft.plan(c.robot, c.path, c.bounds, "ic", start=st,
                 options=ft.PlanOptions(accuracy=False))
    assert p2.status is ft.Status.OPTIMAL and "remainder" in p2.message
    assert "widened" not in p2.message
    # verified against the bounds themselves (the check's own tolerance, PEAK)
    assert p2.verification.worst_constrained[1] <= PEAK
    # the first part plus the re-plan take T: the re-plan can only improve on the plan's own
    # continuation, which is optimal (principle of optimality) on that grid (measured 1e-9;
    # both solves at the solver's tolerance, T_REL_SAME_PROBLEM's reason)
    assert "acceptable" not in p.message + p2.message
    assert abs(t + p2.duration - p.duration) <= T_REL_SAME_PROBLEM * p.duration
    # the concatenated trajectory is continuous at t: every signal of order below p = 4 to
    # 1e-6 of its bound (the equality rows hold to 1e-8, state_at inverts t(u) to round-off)
    a, b = p.sample(1000.0), p2.sample(1000.0)
    k = int(round(t * 1000))
    assert a.t[k] == pytest.approx(t, abs=1e-12)
    np.testing.assert_allclose(b.q[0], a.q[k], atol=1e-9)
    for key, bound in (("link_velocity", 6.0), ("link_acceleration", 50.0),
                       ("link_jerk", 400.0)):
        np.testing.assert_allclose(b.signals[key][0], a.signals[key][k], atol=1e-6 * bound,
                                   err_msg=key)
    # and it ends at rest at the path's end
    np.testing.assert_allclose(b.q[-1], c.path.q_end, atol=1e-12)
    np.testing.assert_allclose(b.signals["link_velocity"][-1], 0.0, atol=1e-9)


def test_replan_reads_bounds_tabulated_in_s_of_the_path_given(get_case):
    # a motor torque bound tabulated in s of the whole path: tight (1 N m) up to s = 0.4,
    # 3 N m from s = 0.45 on.  A re-plan from a state past s = 0.45 plans the rest of the
    # path, where the table is the constant 3: it must equal the re-plan under the constant
    # bound from the same state (round-off; read in the sub-path's own coordinate, the tight
    # part of the table would fall on the start of the re-plan instead)
    c = get_case("qb-2dof")
    mt = c.bounds.motor_torque
    table = ft.Bound(lower=np.outer([1.0, 1.0, 3.0, 3.0], mt.lower / 3.0),
                     upper=np.outer([1.0, 1.0, 3.0, 3.0], mt.upper / 3.0),
                     s_table=np.array([0.0, 0.4, 0.45, 1.0]))
    const = ft.Bounds(**{**{k: getattr(c.bounds, k) for k in ("link_velocity",
                         "link_acceleration", "motor_angle", "motor_velocity",
                         "elastic_deflection")}, "motor_torque": mt})
    tab = ft.Bounds(**{**{k: getattr(const, k) for k in ("link_velocity",
                       "link_acceleration", "motor_angle", "motor_velocity",
                       "elastic_deflection")}, "motor_torque": table})
    first = ft.plan(c.robot, c.path, tab, "ed", options=ft.PlanOptions(grid=100))
    assert first.status is ft.Status.OPTIMAL
    t = 0.8 * first.duration
    state = first.state_at(t)
    assert state.s > 0.5
    a = ft.plan(c.robot, c.path, tab, "ed", start=state, options=ft.PlanOptions(grid=100))
    b = ft.plan(c.robot, c.path, const, "ed", start=state, options=ft.PlanOptions(grid=100))
    assert a.status is b.status is ft.Status.OPTIMAL
    assert a.duration == pytest.approx(b.duration, rel=1e-9)
