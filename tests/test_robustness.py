"""Answers before solving: paths outside the joint limits or singular, and problems that are
infeasible at some point of the path whatever the motion elsewhere."""


import numpy as np
import pytest

import flextopp as ft
from flextopp.transcription import transcribe
from flextopp.transcription.screening import screen
from tolerances import PEAK, T_REL_SAME_PROBLEM


def _mid_motor_angle_case(get_case, half_width_mid: float):
    """qb-2dof-vertical on a straight path through q = 0 (arm horizontal, largest gravity
    torque), link acceleration 2 rad/s^2 and a motor-angle bound of joint 1 narrowed to
    ``half_width_mid`` around s = 0.5."""
    c = get_case("qb-2dof-vertical")
    path = ft.StraightPath([-0.5, -0.5], [0.5, 0.5])
    st = np.array([0.0, 0.4, 0.5, 0.6, 1.0])
    lo = np.full((5, 2), -1.75)
    lo[2, 0] = -half_width_mid
    keep = ("link_velocity", "motor_velocity", "motor_torque", "elastic_deflection")
    bounds = ft.Bounds(**{k: getattr(c.bounds, k) for k in keep},
                       link_acceleration=ft.Bound.symmetric([2.0, 2.0]),
                       motor_angle=ft.Bound(lo, -lo, st))
    return c.robot, path, bounds


def test_pointwise_infeasibility_is_found_before_solving_and_named(get_case):
    robot, path, bounds = _mid_motor_angle_case(get_case, 0.05)
    # independent reason it is infeasible at s = 0.5: at rest there the motor angle of J1 is
    # q + K^-1 g = 0 + g_1(0) / K_1, far outside +-0.05 rad (and the tabulated bound is
    # interpolated linearly, so it is narrower than the static value on a range around 0.5)
    static = robot.static_elastic_torque(np.zeros((1, 2)))[0, 0] / robot.stiffness[0]
    assert static > 0.3
    p = ft.plan(robot, path, bounds, "ed")
    # found before any solve: no solver ran, no iteration was spent
    assert p.solver == "none" and p.iterations == 0
    assert p.status is ft.Status.INFEASIBLE
    inf = p.infeasibility
    assert inf.quantity == "motor_angle" and inf.joint == robot.joint_names[0]
    assert inf.s_end is not None and inf.s <= 0.5 <= inf.s_end
    assert "cannot stay within" in str(inf)


def test_screen_passes_the_same_case_with_the_bound_widened(get_case):
    # the same rows with the mid bound wide enough for the static value: nothing to reject
    robot, path, bounds = _mid_motor_angle_case(get_case, 1.75)
    assert screen(transcribe(robot, path, bounds, "ed").canon) is None


@pytest.mark.parametrize("name, method", [("qb-2dof", "r"), ("qb-2dof", "ic"),
                                          ("qb-2dof", "ed"), ("qb-2dof-vertical", "ed"),
                                          ("panda-sea", "ed")])
def test_screen_accepts_the_reference_cases(get_case, name, method):
    c = get_case(name)
    assert screen(transcribe(c.robot, c.path, c.bounds, method).canon) is None


def test_path_outside_joint_limits_is_rejected_with_joint_limit_and_s(get_case):
    c = get_case("qb-2dof")
    path = ft.StraightPath([0.0, 0.0], [4.5, 4.5])       # URDF limits are +-3.14
    with pytest.raises(ft.PathError) as e:
        ft.plan(c.robot, path, c.bounds, "ed")
    msg = str(e.value)
    assert e.value.joint == c.robot.joint_names[0]
    assert "upper position limit 3.14" in msg and "s in [0.69" in msg
    # the option lets a user plan anyway (the arm's limits are not physical stops, say)
    tr = transcribe(c.robot, path, c.bounds, "ed",
                    options=ft.PlanOptions(check_joint_limits=False))
    assert tr.grid.N == 150


def test_panda_path_through_joint_4_limit_is_rejected(get_case):
    c = get_case("panda-sea")
    q0 = c.path(np.array([0.0]))[0]
    q1 = q0.copy()
    q1[3] = 0.5                                           # joint 4's upper limit is -0.07
    with pytest.raises(ft.PathError) as e:
        transcribe(c.robot, ft.StraightPath(q0, q1), c.bounds, "ed")
    assert e.value.joint == c.robot.joint_names[3]


#: time-derivative order of each bound: under t -> t / c a bound of order p scales by c^p
_ORDER = {"link_velocity": 1, "link_acceleration": 2, "link_jerk": 3, "link_snap": 4,
          "motor_torque": 2}


@pytest.mark.parametrize("method", ["ic", "r"])
@pytest.mark.parametrize("c", [1e-6, 1e6])
def test_time_scaled_bounds_give_exactly_time_scaled_plans(get_case, method, c):
    # qb-2dof moves in the horizontal plane (g = 0), so the rigid torque (M + B) q'' + C q'^2
    # scales like an acceleration: bounds of order p times c^p describe the same problem in
    # a time unit 1/c, whose optimum is T / c.  The solvers see b / kappa with kappa found
    # scale-covariantly (to 1e-12), so the first solves coincide up to round-off (measured
    # 4e-16); the refinement adds the same points to both, and the warm re-solves may take
    # another iteration (33 vs 34 at c = 1e6), ending at two KKT points of the same problem
    # (measured 1.3e-7): T_REL_SAME_PROBLEM
    case = get_case("qb-2dof")
    kw = {k: getattr(case.bounds, k) for k in _ORDER if getattr(case.bounds, k) is not None}
    base = ft.plan(case.robot, case.path, ft.Bounds(**kw), method, options=ft.PlanOptions(grid=60))
    scaled = ft.Bounds(**{k: ft.Bound(b.lower * c ** _ORDER[k], b.upper * c ** _ORDER[k])
                          for k, b in kw.items()})
    p = ft.plan(case.robot, case.path, scaled, method, options=ft.PlanOptions(grid=60))
    assert base.status is p.status is ft.Status.OPTIMAL
    assert abs(p.duration * c - base.duration) <= T_REL_SAME_PROBLEM * base.duration


def test_duration_error_estimate_brackets_the_true_error(get_case):
    # independent reference: the same problem on a grid 8x finer, whose own error is ~64x
    # smaller (second-order convergence, docs/bench/planners.md); at second order the
    # estimate |T_N - T_N/2| is 3x the true error T_N - T_ref (measured 4.4x here: it is
    # meant to over- rather than under-state, see planner._with_error)
    c = get_case("qb-2dof")
    p = ft.plan(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(grid=100))
    ref = ft.plan(c.robot, c.path, c.bounds, "ed",
                  options=ft.PlanOptions(grid=800, accuracy=False))
    true = p.duration - ref.duration
    assert p.duration_error is not None and ref.duration_error is None
    assert 1.0 * true <= p.duration_error <= 6.0 * true, (p.duration_error, true)
    d = p.summary_dict()          # the JSON carries it, also relative to T (arithmetic only)
    assert d["duration_error_rel"] == pytest.approx(p.duration_error / p.duration, rel=1e-12)


@pytest.mark.parametrize("name, method", [("qb-2dof", "ed"), ("panda-sea", "ed"),
                                          ("qb-2dof", "r")])
def test_the_second_grid_reusing_the_plans_dynamics_is_the_fresh_second_grid(get_case, name,
                                                                           method):
    # the accuracy estimate's grid N / 2 built from the plan's transcription (its dynamics
    # at the shared points, differenced on the fine grid) against one transcribed afresh
    # (7-point stencils at every point): the same NLP up to the derivatives' truncation
    # (~1e-9 relative), so the same T_N/2, and the same points and bounds
    from dataclasses import replace
    from flextopp.planner import COARSE_TOL, _local_solve
    from flextopp.transcription.quartic import PiecewiseQuartic
    c = get_case(name)
    o = ft.PlanOptions(grid=150)
    fine = transcribe(c.robot, c.path, c.bounds, method, options=o)
    half = replace(o, grid=75)
    reused = fine.coarsened(half)
    fresh = transcribe(c.robot, c.path, c.bounds, method, options=half, check=False)
    assert np.array_equal(reused.u, fresh.u) and reused.grid.N == 75
    T = []
    for tr in (reused, fresh):
        for a, b in zip(tr.canon, fresh.canon):
            assert np.array_equal(a.lower, b.lower) and np.array_equal(a.upper, b.upper)
        sol = _local_solve(tr, tr.constant_guess(), tr.time_scale(), tol=COARSE_TOL)
        assert sol.outcome.value == "optimal"
        T.append(PiecewiseQuartic(tr.grid, sol.z).duration)
    # (T_REL_SAME_PROBLEM: two KKT points of one NLP; measured 0 (R: no dynamics), 2.4e-10 and 3.7e-10 relative)
    assert abs(T[0] - T[1]) <= T_REL_SAME_PROBLEM * T[1], T


def test_auto_grid_meets_its_tolerance(get_case):
    # grid="auto" doubles N from 50 until the estimate is below tolerance * T; the true
    # error against the 8x refined grid must then be below the tolerance too (the estimate
    # over-states it, test above)
    c = get_case("qb-2dof")
    p = ft.plan(c.robot, c.path, c.bounds, "r", options=ft.PlanOptions(grid="auto",
                                                                        tolerance=2e-4))
    ref = ft.plan(c.robot, c.path, c.bounds, "r",
                  options=ft.PlanOptions(grid=8 * p.grid, accuracy=False))
    assert p.status is ft.Status.OPTIMAL and p.grid >= 100
    assert p.duration_error <= 2e-4 * p.duration
    assert abs(p.duration - ref.duration) <= 2e-4 * ref.duration


def test_hard_feasible_ed_case_plans_optimal(get_case):
    # a randomized case on which IPOPT from the constant start ran into its iteration limit
    # (1,704 iterations, 48 s, then bound_exceeded); the banded solver plans it.  Checked:
    # optimal means the dense check of every bound passed (<= PEAK) on fresh dynamics
    c = get_case("qb-2dof-vertical")
    wp = [[-0.1042, -0.5404], [-0.082, -0.3159], [0.0485, -0.0434], [0.1629, 0.1655],
          [0.139, 0.2017], [-0.0473, 0.0647], [-0.2792, -0.0897], [-0.429, -0.0935],
          [-0.3693, 0.2209]]
    f = dict(link_velocity=2.654, link_acceleration=0.3861, motor_angle=1.7387,
             motor_velocity=0.6404, motor_torque=0.5419, elastic_deflection=1.5636)
    b = ft.Bounds(**{k: ft.Bound(getattr(c.bounds, k).lower * v, getattr(c.bounds, k).upper * v)
                     for k, v in f.items()})
    p = ft.plan(c.robot, ft.SplinePath(np.array(wp)), b, "ed", options=ft.PlanOptions(grid=150))
    assert p.status is ft.Status.OPTIMAL, p.message
    assert p.verification.worst_constrained[1] <= PEAK
    # its own accuracy estimate (|T_150 - T_75|) agrees with a second one from N = 100: at
    # second order T_100 - T_150 = 1.25 error_150 and |T_150 - T_75| = 3 error_150; the two
    # agree within a factor 3 (a hard case: active sets change between grids)
    p100 = ft.plan(c.robot, ft.SplinePath(np.array(wp)), b, "ed",
                   options=ft.PlanOptions(grid=100, accuracy=False))
    assert p100.status is ft.Status.OPTIMAL
    other = 3 * (p100.duration - p.duration) / 1.25
    assert other / 3 <= p.duration_error <= 3 * other, (p.duration_error, other)


def test_time_limit_applies_to_the_whole_plan(get_case):
    # a limit far below what panda-sea ED needs (~0.3 s here): the status says so, no
    # fallback or retry starts after it, and a returned trajectory says it exceeds a bound
    c = get_case("panda-sea")
    p = ft.plan(c.robot, c.path, c.bounds, "ed", options=ft.PlanOptions(time_limit=0.05))
    assert p.status is ft.Status.TIME_LIMIT
    assert "IPOPT" not in p.message                  # no fallback after the deadline
    if p.b is not None:
        assert p.verification is not None


def test_refinement_brings_a_narrow_peak_within_its_bound(get_case):
    # case 165 of the randomized benchmark: the first solve's motor velocity peaks at 1.054
    # between the constraint points; each verification-driven re-solve adds the points where
    # the dense check failed (its located peaks), and within the default of up to 8 the
    # check passes.  Both verdicts agree with 400 points an interval (to 1e-5 measured;
    # 1e-3 is 5x below the check's tolerance)
    from flextopp.trajectory import signals_at
    from flextopp.verify import normalised

    def worst(p):
        uf = np.linspace(0, 1, 100 * 400 + 1)
        vf, sf = signals_at(p.b, p.robot, p.path, uf)[0], p.path.phi(uf)
        return max(float(normalised(vf[q.value], *p.bounds.get(q).at(sf)).max())
                   for q in p.constrained)

    c = get_case("qb-2dof")
    wp = np.round(np.array([
        [-0.7853981633974483, -0.7853981633974483], [-0.6653845076073304, -0.7030407605833735],
        [0.033289220819536114, -0.12198990269909787], [0.22995347221017443, -0.08360532102754845],
        [-0.14578164305519212, 0.24414072526051717], [-0.07146307565944082, 0.15526081262080418],
        [0.53284647453701, 0.4627528089706226], [0.5084317630786347, 0.6638809573569813],
        [0.7853981633974483, 0.7853981633974483]]), 6)
    f = {"link_velocity": 1.772179, "link_acceleration": 2.26756, "motor_angle": 2.202355,
         "motor_velocity": 0.651421, "motor_torque": 2.498696, "elastic_deflection": 0.476967}
    b = ft.Bounds(**{k: ft.Bound(getattr(c.bounds, k).lower * v, getattr(c.bounds, k).upper * v)
                     for k, v in f.items()})
    few = ft.plan(c.robot, ft.SplinePath(wp), b, "ed",
                  options=ft.PlanOptions(grid=100, refinements=0, accuracy=False))
    assert few.status is ft.Status.BOUND_EXCEEDED          # the dense check says so
    assert few.verification.worst_constrained[1] == pytest.approx(worst(few), abs=1e-3)
    assert worst(few) > 1.04
    p = ft.plan(c.robot, ft.SplinePath(wp), b, "ed", options=ft.PlanOptions(grid=100))
    assert p.status is ft.Status.OPTIMAL and p.verification.worst_constrained[1] <= PEAK
    assert worst(p) <= PEAK + 1e-3
