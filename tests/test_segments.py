"""Paths made of segments: stops run the parts' plans one after the other, passes join the
segments into one path (C^4 checked at the junction), sampled as one trajectory."""

import numpy as np
import pytest

import flextopp as ft
from tolerances import T_REL

A, M, B = np.full(2, -np.pi / 4), np.array([0.1, 0.1]), np.full(2, np.pi / 4)


def test_stop_and_go_equals_the_two_plans_and_a_pass_is_faster(get_case, get_plan):
    c = get_case("qb-2dof")
    s1, s2 = ft.StraightPath(A, M), ft.StraightPath(M, B)
    stop = ft.plan_segments(c.robot, [s1, s2], c.bounds, "ed", junctions="stop")
    p1, p2 = (ft.plan(c.robot, s, c.bounds, "ed") for s in (s1, s2))
    assert stop.status is ft.Status.OPTIMAL and len(stop.parts) == 2
    # the same two problems, solved the same way: the same T to round-off
    assert stop.duration == pytest.approx(p1.duration + p2.duration, rel=1e-12)
    tr = stop.sample(1000.0)
    # one time grid, stopped at the junction (rest: velocity zero there)
    assert np.allclose(np.diff(tr.t)[:-1], 1e-3)
    k = int(np.argmin(np.abs(tr.t - p1.duration)))
    assert np.abs(tr.signals["link_velocity"][k]).max() < 0.02 * 6.0   # within 1 ms of rest
    np.testing.assert_allclose(tr.q[-1], B, atol=1e-12)
    # a pass through the (collinear, so C^4) junction: one plan on the joined path, which
    # is the straight path A -> B re-parametrised linearly: the same T as that plan (the
    # grids differ only by round-off of the knot), and faster than stopping
    pas = ft.plan_segments(c.robot, [s1, s2], c.bounds, "ed", junctions="pass")
    whole = get_plan("qb-2dof", "ed")
    assert pas.status is ft.Status.OPTIMAL and len(pas.parts) == 1
    assert abs(pas.duration - whole.duration) <= T_REL * whole.duration
    assert pas.duration < 0.9 * stop.duration            # measured 0.719 s vs 0.862 s


def test_pass_junction_of_a_curved_path_is_continuous(get_case):
    """A spline split in two at s = 0.4 and joined again: a C^4 junction, one continuous
    motion through it; its T is the spline's own (same geometric path)."""
    c = get_case("qb-2dof")
    rng = np.random.default_rng(4)
    w = np.linspace(A, B, 9) + np.r_[0, *rng.uniform(-0.1, 0.1, 7), 0][:, None] * [1, -1]
    P = ft.SplinePath(w)
    parts = [ft.SubPath(P, 0.0, 0.4), ft.SubPath(P, 0.4, 1.0)]
    pas = ft.plan_segments(c.robot, parts, c.bounds, "ed", junctions="pass")
    ref = ft.plan(c.robot, P, c.bounds, "ed")
    assert pas.status is ft.Status.OPTIMAL
    # the tangent lengths reproduce P's own coordinate (0.4 / 0.6): the same problem up to
    # the round-off of the joined coordinate
    assert pas.knots[1] == pytest.approx(0.4, abs=1e-12)
    assert abs(pas.duration - ref.duration) <= 1e-6 * ref.duration
    tr = pas.sample(2000.0)
    k = int(np.argmin(np.abs(tr.s - 0.4)))
    # continuous in every bounded signal across the junction: the steps between samples
    # there are of the size of the steps just before and after it (a jump of the motor
    # torque, as at a stop, is 10^3 times a step of 0.5 ms); 3x: the slope may change
    for key in ("link_velocity", "link_acceleration", "motor_angle", "motor_velocity",
                "motor_torque"):
        d = np.abs(np.diff(tr.signals[key], axis=0)).max(axis=1)
        near = max(d[k - 40:k - 3].max(), d[k + 3:k + 40].max())
        assert d[k - 3:k + 3].max() <= 3.0 * near, key


def test_a_junction_that_is_not_c4_cannot_be_passed(get_case):
    c = get_case("qb-2dof")
    s1, s2 = ft.StraightPath(A, M), ft.StraightPath(M, np.array([0.5, 0.2]))
    with pytest.raises(ft.PathError) as e:
        ft.plan_segments(c.robot, [s1, s2], c.bounds, "ed", junctions="pass")
    assert e.value.field == "segments" and "junction 0" in str(e.value)
    assert "order 1" in str(e.value)          # the tangents differ (a corner)
    # a stop there is fine
    p = ft.plan_segments(c.robot, [s1, s2], c.bounds, "r", junctions=["stop"])
    assert p.status is ft.Status.OPTIMAL
    # positions that do not match, and wrong junction kinds: typed errors
    with pytest.raises(ft.InvalidInputError) as e:
        ft.plan_segments(c.robot, [s1, ft.StraightPath(M + 0.1, B)], c.bounds, "r")
    assert "does not start where" in str(e.value)
    with pytest.raises(ft.InvalidInputError) as e:
        ft.plan_segments(c.robot, [s1, s2], c.bounds, "r", junctions=["go"])
    assert e.value.field == "junctions[0]"


def test_waypoint_segments_and_boundary_states_of_the_whole(get_case):
    """Segments given as waypoint lists (splined), stopped at the junction, with a start in
    motion: the start state is in the coordinate of the whole path, the sampled motion
    starts at that speed and ends at rest at the last waypoint."""
    c = get_case("qb-2dof")
    w1 = np.linspace(A, M, 8) + np.r_[0, 0.02, 0.03, 0.03, 0.02, 0.01, 0.005, 0][:, None]
    w2 = np.linspace(M, B, 8)
    p = ft.plan_segments(c.robot, [w1, w2], c.bounds, "r", junctions="stop",
                         start=ft.PathState(0.8))
    assert p.status is ft.Status.OPTIMAL and len(p.parts) == 2
    tr = p.sample(1000.0)
    # equality row on s_dot (relaxed by 1e-8); s_dot is of the whole path's coordinate
    assert tr.s_dot[0] == pytest.approx(0.8, rel=1e-7)
    assert tr.s[0] == 0.0 and tr.s[-1] == pytest.approx(1.0, abs=1e-12)
    # the part's spline through its end waypoint, evaluated at s = 1 of the whole through
    # the knots' map (measured exact); 1e-9 allows that map's round-off times the spline's
    # slope
    np.testing.assert_allclose(tr.q[-1], B, atol=1e-9)
    # the first part alone, from the same state in its own coordinate (s_dot / its length)
    L = p.part_span[0][1] - p.part_span[0][0]
    alone = ft.plan(c.robot, ft.SplinePath(w1), c.bounds, "r", start=ft.PathState(0.8 / L))
    assert p.parts[0].duration == pytest.approx(alone.duration, rel=1e-12)


def test_bounds_tabulated_in_s_of_the_whole_are_read_on_each_part(get_case):
    # a stop-and-go path whose motor torque bound, tabulated in s of the whole, is 1/2 of
    # the nominal up to the junction k and ramps to nominal over 1e-6 after it: each part
    # must be the plan of its leg under the table written by hand in the leg's own
    # coordinate, sigma = (s - a) / (e - a) (the same NLP: T to round-off)
    c = get_case("qb-2dof")
    s1, s2 = ft.StraightPath(A, M), ft.StraightPath(M, B)
    k = ft.plan_segments(c.robot, [s1, s2], c.bounds, "r", junctions="stop").part_span[0][1]
    mt = c.bounds.motor_torque
    f = np.array([0.5, 0.5, 1.0, 1.0])
    tab = ft.Bound(np.outer(f, mt.lower), np.outer(f, mt.upper),
                   s_table=np.array([0.0, k, k + 1e-6, 1.0]))
    kw = {n: getattr(c.bounds, n) for n in ("link_velocity", "link_acceleration")}
    seg = ft.plan_segments(c.robot, [s1, s2], ft.Bounds(**kw, motor_torque=tab), "r",
                           junctions="stop")
    half = ft.Bound(0.5 * mt.lower, 0.5 * mt.upper)
    g = np.array([0.5, 1.0, 1.0])
    own = ft.Bound(np.outer(g, mt.lower), np.outer(g, mt.upper),
                   s_table=np.array([0.0, 1e-6 / (1.0 - k), 1.0]))
    p1 = ft.plan(c.robot, s1, ft.Bounds(**kw, motor_torque=half), "r")
    p2 = ft.plan(c.robot, s2, ft.Bounds(**kw, motor_torque=own), "r")
    assert seg.status is ft.Status.OPTIMAL
    assert seg.parts[0].duration == pytest.approx(p1.duration, rel=1e-9)
    assert seg.parts[1].duration == pytest.approx(p2.duration, rel=1e-9)
    # (read in each part's own coordinate, the table's tight half would cover part 2's start)
