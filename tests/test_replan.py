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
    # whole is optimal: t + T_rest = T.  The re-plan is the remainder of the plan's own NLP
    # (its points, warm from its iterate), so only the solver's tolerance and the state's
    # projection separate them: measured -1.6e-9 and 5.5e-8 relative at t = 0.1, 0.3
    # (-2.5e-5 and -6.7e-5 on a fresh grid of the rest, the two discretisations')
    assert t + r.duration == pytest.approx(base.duration, rel=1e-6)
    assert "(warm start)" in r.message and "remainder" in r.message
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
    # the exact model, each re-plan's references taking over without a step (bumpless):
    # the executed peaks are the plan's, 1.0000 torque and 1.0003 velocity measured, inside
    # the dense contract of 1e-3, so exit 0 (5 would be an executed bound exceeded)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "12 re-plans, latency median" in out.stdout
    assert "Traceback" not in out.stderr


def test_the_command_line_holds_the_bounds_with_a_stiffness_error_by_a_margin():
    base = [sys.executable, "-m", "flextopp", "simulate", "--robot", "qb-2dof", "--method",
            "ed", "--stiffness-error", "5", "--replan", "20"]
    held = subprocess.run(base + ["--replan-margin", "3"], capture_output=True, text=True,
                          timeout=300)
    assert held.returncode == 0, held.stdout + held.stderr
    assert "exceeds its bound" not in held.stdout
    # the references stepping at each re-plan: the PD loop's answer to the step exceeds the
    # torque bound even with the margin (1.052 measured), exit 5 with the peak named
    step = subprocess.run(base + ["--replan-margin", "3", "--handover", "at_once"],
                          capture_output=True, text=True, timeout=300)
    assert step.returncode == 5, step.stdout + step.stderr
    assert "the executed motor_torque peaks at" in step.stderr
    bad = subprocess.run(base + ["--replan-margin", "70"], capture_output=True, text=True,
                         timeout=300)
    assert bad.returncode == 2 and "simulation.replan_margin" in bad.stderr
    late = subprocess.run(base + ["--replan-margin", "3", "--replan-latency", "20"],
                          capture_output=True, text=True, timeout=300)
    assert late.returncode == 0, late.stdout + late.stderr
    assert "taking over 20 ms after their measurement" in late.stdout
    assert "Traceback" not in bad.stderr + step.stderr + held.stderr + late.stderr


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


def test_rescaled_dynamics_are_the_remainders_own(case, base):
    # the plan's own projected dynamics (its final transcription at N = 150: derivatives
    # from 5-point differences of neighbouring points), rescaled to the remainder's
    # coordinate v (each u-derivative times x_t^order), against the dynamics projected
    # afresh on the RemainderRetiming at the same points with the 7-point stencil (an
    # independent computation); the differences' truncation is ~3e-6 relative in the second
    # derivatives at this spacing (core.dynamics.MAX_SAMPLED_SPACING), so 1e-5 of the largest
    from flextopp.core.dynamics import project_dynamics, rescaled_dynamics, take_dynamics
    from flextopp.path.states import RemainderRetiming, SubPath
    tr = base.seed.tr
    st = base.state_at(0.3)
    s0 = float(st.s)
    x_t = st.origin.remainder_start(s0)
    keep = np.flatnonzero(tr.u > 1.0 - x_t + 1e-6)
    v = 1.0 - (1.0 - tr.u[keep]) / x_t
    rem = RemainderRetiming(SubPath(case.path, s0), tr.path, x_t)
    got = rescaled_dynamics(take_dynamics(tr.pd, tr.pd, keep), x_t, v)
    want = project_dynamics(case.robot, rem, v, stencil=7)
    for name in ("q", "q1", "q2", "q3", "q4", "m", "m1", "m2", "c", "c1", "c2", "g", "g1",
                 "g2"):
        a, b = getattr(got, name), getattr(want, name)
        assert np.abs(a - b).max() <= 1e-5 * max(1.0, float(np.abs(b).max())), name


def test_a_replan_starts_from_the_plans_own_solve(case, base):
    # the re-plan of a plan's state is the remainder of that plan's NLP on its own points,
    # warm from its final iterate (flextopp.solvers.banded.MappedWarm): t + T_rest = T to
    # T_REL_SAME_PROBLEM (Bellman on one discretisation, two KKT points to tol 1e-9:
    # measured -1.6e-9 to 5.5e-8), and the same NLP solved without the old multipliers
    # (from the old motion alone) reaches the same T, in more iterations
    from dataclasses import replace
    from flextopp.planner import ON_SEED, Seed, _solve_refined
    from flextopp.transcription.problem import remainder_problem, transcribe
    from flextopp.transcription.quartic import PiecewiseQuartic
    from tolerances import T_REL_SAME_PROBLEM
    assert isinstance(base.seed, Seed)
    assert base.seed.tr.start.origin is None        # (no chain of plans before it)
    for t in (0.1, 0.3, 0.5):
        st = base.state_at(t)
        r = replan(base, st)
        assert r.status is ft.Status.OPTIMAL and ON_SEED in r.message
        assert "acceptable level" not in r.message
        assert abs(t + r.duration - base.duration) <= T_REL_SAME_PROBLEM * base.duration
        assert r.seed is not None and r.seed.tr.start.origin is None
        sub = ft.SubPath(case.path, float(st.s))
        tr = transcribe(case.robot, sub, case.bounds, "ed",
                        options=replace(base.options, accuracy=False), start=sub.state(st),
                        check=False)
        rem_tr, z0, point_of = remainder_problem(tr, seed=base.seed.tr)
        assert not rem_tr.own_points and np.all(point_of[rem_tr.u >= rem_tr.grid.u[1]] >= 0)
        # a refinement keeps the old points (it adds its own to them)
        extra = 0.5 * (rem_tr.u[-3:-1] + rem_tr.u[-2:])
        assert np.isin(rem_tr.u, rem_tr.resample(extra).u).all()
        cold = _solve_refined(rem_tr, tr.quantities)
        assert "acceptable level" not in cold.sol.message
        T_cold = PiecewiseQuartic(cold.tr.grid, cold.sol.z).duration
        assert abs(T_cold - r.duration) <= T_REL_SAME_PROBLEM * r.duration
        assert r.iterations < cold.effort.iterations


def test_a_plan_without_its_seed_replans_the_usual_way(base):
    # without the seed (a plan of IPOPT, or rebuilt from its fields) a re-plan takes a fresh
    # transcription of the rest of the path: the same T to the two discretisations (the
    # plan's own error estimate is ~1e-4 relative)
    from dataclasses import replace
    from flextopp.planner import ON_SEED
    p2 = replace(base, seed=None)
    a, b = replan(base, base.state_at(0.3)), replan(p2, p2.state_at(0.3))
    assert a.status is b.status is ft.Status.OPTIMAL
    assert ON_SEED in a.message and ON_SEED not in b.message
    assert b.duration == pytest.approx(a.duration, rel=2e-4)


def test_a_replan_of_a_plan_that_ended_in_motion_stops_at_the_end(case, base):
    # a plan to an end in motion, re-planned to rest: its own remainder would end in
    # motion (a rest end has no rows of its own: its re-timing, phi'(1) = 0, is the stop),
    # so the re-plan is not taken from it; it stops at s = 1 (s_dot there 0 to round-off
    # of the path speed) and its T is that of the fresh rest-to-rest plan of the rest from
    # the same state (planned without the origin; T_REL_SAME_PROBLEM: the same NLP)
    from dataclasses import replace
    from flextopp.planner import ON_SEED
    moving = ft.plan(case.robot, case.path, case.bounds, "ed",
                     end=ft.PathState(s_dot=0.5 / base.duration))
    assert moving.status is ft.Status.OPTIMAL and moving.seed is not None
    st = moving.state_at(0.3 * moving.duration)
    r = ft.plan(case.robot, case.path, case.bounds, "ed", start=st)
    assert r.status is ft.Status.OPTIMAL and ON_SEED not in r.message
    from tolerances import T_REL_SAME_PROBLEM
    assert r.path.end_speed == 0.0
    assert abs(r.state_at(r.duration).s_dot) <= 1e-9 * abs(st.s_dot)
    fresh = ft.plan(case.robot, case.path, case.bounds, "ed", start=replace(st, origin=None))
    assert r.duration == pytest.approx(fresh.duration, rel=T_REL_SAME_PROBLEM)


def test_a_replan_with_a_lower_bound_is_certified(case):
    # options.bound asks for the relaxation's certificate: a seeded re-plan does not skip it
    # (a coarse grid: the relaxation's cost grows fast with N)
    from dataclasses import replace
    small = ft.plan(case.robot, case.path, case.bounds, "r", options=ft.PlanOptions(grid=20))
    assert small.seed is not None
    r = replan(small, small.state_at(0.3 * small.duration),
               options=replace(small.options, accuracy=False, bound=True))
    assert r.certificate is not None and r.lower_bound <= r.duration * (1 + 1e-9)


def _narrowed(case, m):
    b = case.bounds
    return ft.Bounds(**{k: getattr(b, k) for k in ("link_velocity", "link_acceleration",
                                                   "motor_angle", "elastic_deflection")},
                     motor_velocity=b.motor_velocity.upper * (1 - m),
                     motor_torque=b.motor_torque.upper * (1 - m))


def test_a_margin_is_the_plan_of_the_narrowed_bounds(case, base):
    # a state where neither motor bound is within 3 % of active: the margin only narrows
    m = 0.03
    t = next(t for t in np.arange(0.05, 0.6, 0.01)
             if np.all(np.abs(base.at_time(np.array([t])).signals["motor_velocity"][0])
                       < 0.96 * case.bounds.motor_velocity.upper))
    st = base.state_at(float(t))
    r = replan(base, st, margin=m)
    assert r.status is ft.Status.OPTIMAL and "margin kept: motor_torque 3 %" in r.message
    assert "widened" not in r.message
    # its bounds (and verification) are the narrowed ones it was planned with; the bounds
    # given are kept for a re-plan of it, which narrows them again, not twice
    assert r.given_bounds is base.bounds
    np.testing.assert_array_equal(r.bounds.motor_torque.upper, (1 - m) * 3.0)
    again = replan(r, r.state_at(0.1), margin=m)
    assert again.status is ft.Status.OPTIMAL and again.given_bounds is base.bounds
    np.testing.assert_array_equal(again.bounds.motor_torque.upper, (1 - m) * 3.0)
    # the same rest of the path from the same state with the bounds narrowed by hand, on a
    # fresh grid: the two discretisations agree to ~1e-4 (measured 2.5e-5..6.7e-5 between a
    # re-plan on its plan's points and a fresh grid of the rest, docs/method.md §12)
    fresh = ft.plan(case.robot, case.path, _narrowed(case, m), "ed", start=st,
                    options=ft.PlanOptions(grid=base.grid, accuracy=False))
    assert r.duration == pytest.approx(fresh.duration, rel=2e-4)
    # narrower bounds cannot be faster (Bellman: the rest of the plan is optimal)
    assert t + r.duration > base.duration * (1 + 1e-4)
    sig = r.sample(20000).signals
    for q in ("motor_torque", "motor_velocity"):
        assert np.abs(sig[q]).max() <= (1 - m) * getattr(case.bounds, q).upper.max() \
            * (1 + r.dense_tolerance)


def test_a_state_beyond_a_narrowed_bound_returns_inside_it(case, base):
    from flextopp.replanning import RECOVERY
    m = 0.03
    # t = 0.3 s: joint J2's motor velocity is on its bound (3 rad/s), beyond 0.97 * 3
    st = base.state_at(0.3)
    v0 = base.at_time(np.array([0.3])).signals["motor_velocity"][0]
    assert abs(v0[1]) > (1 - m) * 3.0
    r = replan(base, st, margin=m)
    assert r.status is ft.Status.OPTIMAL, r.message
    assert "widened at the start for J2" in r.message
    smp = r.sample(20000)
    v = smp.signals["motor_velocity"]
    # it starts at the state's own velocity (the dense contract's 1e-3 of the bound) ...
    assert v[0] == pytest.approx(v0, abs=3e-3)
    # ... never past the bound given, and is inside the narrowed bound once the motion has
    # covered what it does in RECOVERY at the start's speed (2 * RECOVERY: the speed changes)
    assert np.abs(v).max() <= 3.0 * (1 + r.dense_tolerance)
    later = smp.t >= 2 * RECOVERY
    assert np.abs(v[later]).max() <= (1 - m) * 3.0 * (1 + r.dense_tolerance)


def test_margin_errors_are_typed(base):
    for bad, field in ((0.7, "margin.motor_torque"), ({"link_snap": 0.1}, "margin.link_snap"),
                       ({"motor_tork": 0.1}, "margin"), ({"motor_torque": "x"},
                                                         "margin.motor_torque")):
        with pytest.raises(ft.InvalidInputError, match=field.replace(".", r"\.")):
            replan(base, base.state_at(0.2), margin=bad)
    with pytest.raises(ft.InvalidInputError, match="replan_margin"):
        ft.simulate(base, ft.SimulationOptions(replan_rate=20.0, replan_margin=0.6))
    with pytest.raises(ft.InvalidInputError, match="replan_margin"):   # (no re-plans)
        ft.simulate(base, ft.SimulationOptions(replan_margin=0.03))
    with pytest.raises(ft.InvalidInputError, match="replan_handover"):
        ft.simulate(base, ft.SimulationOptions(replan_rate=20.0, replan_handover="blend"))


def test_replanning_holds_the_bounds_a_stiffness_error_breaks_open_loop(base):
    tol = base.dense_tolerance
    err = dict(stiffness_error=0.05)
    open_loop = ft.simulate(base, ft.SimulationOptions(**err))
    # open loop the PD loop's answer to the stiffer springs exceeds the torque bound
    # (1.0066 measured)
    assert open_loop.peaks["motor_torque"] > 1 + tol
    held = ft.simulate(base, ft.SimulationOptions(**err, replan_rate=20.0, replan_margin=0.03))
    assert held.replan_failures == 0
    # with a margin the loop plans once more at t = 0 (its own plan keeps the margin from
    # the start): 13 re-plans on the 0.74 s motion
    assert len(held.replan_seconds) == 13
    assert not held.exceeded, held.peaks          # torque 0.9915, velocity 0.971 measured
    # the re-plans follow the path closer than the open loop (8.6e-3 against 1.6e-2 rad)
    assert held.tracking_error < open_loop.tracking_error
    # without the margin every bang-bang phase leaves the loop no headroom (1.0211 measured,
    # and states measured beyond a bound cannot be re-planned from)
    bare = ft.simulate(base, ft.SimulationOptions(**err, replan_rate=20.0))
    assert bare.exceeded


def test_a_simulated_latency_still_holds_the_bounds(base):
    # each re-plan takes over 20 ms after its measurement, planned from the state predicted
    # that far along the references in force: with the 5 % stiffness error and the 3 %
    # margin the bounds still hold (torque 0.9915, velocity 0.9713 measured; 0.9853, 0.9716
    # at 40 ms), and on the exact model the link follows the plan as without re-plans
    # (2.5e-5 rad measured; 1e-4 is a hundredth of the +5 % plant's 8.6e-3 and 30x the PD
    # loop's own lag on the exact model, 3e-6 open loop)
    err = ft.SimulationOptions(stiffness_error=0.05, replan_rate=20.0, replan_margin=0.03,
                               replan_latency=0.02)
    held = ft.simulate(base, err)
    assert not held.exceeded, held.peaks
    assert held.replan_latency == 0.02 and len(held.replan_seconds) == 13
    assert 0 <= held.replan_late <= 12       # (the re-plan at t = 0 is not one of them)
    assert "taking over 20 ms after their measurement" in held.summary()
    exact = ft.simulate(base, ft.SimulationOptions(replan_rate=20.0, replan_latency=0.02))
    assert not exact.exceeded, exact.peaks
    assert exact.tracking_error < 1e-4


@pytest.mark.parametrize("latency, step", [(0.0, 51), (0.02, 71), (0.0305, 82)])
def test_a_replan_takes_over_after_its_latency(base, latency, step):
    # the first re-plan is measured at step 50 (20 Hz at 1 kHz) and takes over `latency`
    # later, rounded up to whole control periods: until then the loop runs the plan given,
    # so its motors move exactly as open loop's, and the first state that differs is the
    # one after the take-over (a step change at once, no margin: nothing else differs)
    err = dict(stiffness_error=0.05)
    open_loop = ft.simulate(base, ft.SimulationOptions(**err))
    r = ft.simulate(base, ft.SimulationOptions(**err, replan_rate=20.0, replan_latency=latency,
                                               replan_handover="at_once"))
    a, b = r.signals["motor_angle"], open_loop.signals["motor_angle"]
    n = min(len(a), len(b))
    assert np.flatnonzero(np.any(a[:n] != b[:n], axis=1))[0] == step
    assert r.replan_latency == pytest.approx(np.ceil(latency * 1000 - 1e-9) / 1000, abs=1e-15)


@pytest.mark.parametrize("opts, field", [
    (dict(replan_rate=20.0, replan_latency=-0.01), "simulation.replan_latency"),
    (dict(replan_latency=0.01), "simulation.replan_latency"),
    (dict(replan_rate=20.0, replan_latency=0.05), "simulation.replan_latency"),
    (dict(replan_rate=20.0, replan_latency=float("nan")), "simulation.replan_latency")])
def test_latency_errors_are_typed(base, opts, field):
    # negative or not a number, without re-plans, or not below one re-plan period (50 ms
    # at 20 Hz): a typed error naming the field, before any simulation
    with pytest.raises(ft.InvalidInputError, match=field.replace(".", r"\.")):
        ft.simulate(base, ft.SimulationOptions(**opts))


def test_a_replans_dense_check_takes_over_its_plans_dynamics(base):
    from flextopp.verify import dense_sampling
    r = replan(base, base.state_at(0.3))
    assert "remainder" in r.message and base.seed is not None and r.seed is not None
    tr = r.seed.tr                      # the remainder's transcription: its grid and path
    args = (tr.grid, tr.robot, tr.path, tr.bounds, r.constrained)
    taken = dense_sampling(*args, reuse=(base.seed.dense, tr.path.x_t))
    fresh = dense_sampling(*args)
    assert np.array_equal(taken.u, fresh.u)
    # the same points of the path (after the first intervals, whose points are not the
    # plan's): the plan's dynamics rescaled are the dynamics projected afresh, up to the
    # sampled differences' truncation (~1e-9 relative, core/dynamics.py) and round-off
    for f_t, f_f in zip(taken.forms, fresh.forms):
        scale = np.abs(f_f.coeffs).max()
        np.testing.assert_allclose(f_t.coeffs, f_f.coeffs, rtol=0, atol=1e-8 * scale)
    # most of them taken over, not projected: the first five intervals (24 points each
    # against the plan's 6 there) and the state's are the fresh ones
    old = base.seed.dense
    u = 1.0 - tr.path.x_t * (1.0 - taken.u)
    j = np.searchsorted(old.u, u - 1e-12)
    own = (j < old.u.size) & (np.abs(old.u[np.minimum(j, old.u.size - 1)] - u) <= 1e-12)
    assert own.mean() > 0.8
    # past the last point of its own (and two more) a point's gravity torque is its plan's,
    # to the bit (g carries no derivative of the coordinate, so it is not rescaled)
    tail = np.arange(u.size) > np.flatnonzero(~own).max() + 2
    assert tail.mean() > 0.7
    assert np.array_equal(taken.pd.g[tail], old.pd.g[j[tail]])


def test_the_remainders_map_is_numpys_polynomial_composition():
    # the remainder's re-timing composes its polynomial with 1 - v by a loop of its own:
    # against NumPy's Polynomial(c)(Polynomial([1, -1])) (the independent implementation it
    # replaces) on random polynomials of degree 1-15 and magnitudes 1e-5..1e5, the same
    # numbers to the last bit (the same operations in the same order)
    from numpy.polynomial import Polynomial

    from flextopp.path.states import _at_one_minus
    rng = np.random.default_rng(5)
    cases = [np.array(c, float) for c in ([0.0, 1.0, 0.0, 0.0], [3.0, 0.0, 0.0, 5.0],
                                          [0.0, 1.0, 2.0, -0.0], [0.0, 2.0, -1.0], [7.0])]
    for _ in range(500):
        d = int(rng.integers(1, 16))
        c = rng.normal(size=d + 1) * 10.0 ** rng.uniform(-5, 5, d + 1)
        c[0] = 0.0 if rng.uniform() < 0.5 else c[0]       # (the re-timing's case: rev(0) = 0)
        cases.append(c)
    for c in cases:
        mine, numpys = _at_one_minus(c), Polynomial(c)(Polynomial([1.0, -1.0])).coef
        # bit for bit (the bytes: assert_array_equal takes -0.0 == 0.0)
        assert mine.shape == numpys.shape and mine.tobytes() == numpys.tobytes(), c
