"""Paths (derivatives, IK) and typed errors for bad input."""

import numpy as np
import pinocchio as pin
import pytest

import flextopp as ft
from flextopp.errors import IKError, InvalidInputError, PathError, RobotModelError
from tolerances import PATH_FD_REL


def _fd_check(path, s):
    """Each derivative order k against a central difference of order k-1."""
    h = 1e-4
    for k in range(1, 5):
        fd = (path(s + h, k - 1) - path(s - h, k - 1)) / (2 * h)
        exact = path(s, k)
        scale = max(np.abs(exact).max(), 1.0)
        assert np.abs(fd - exact).max() <= PATH_FD_REL * scale, k


def test_spline_interpolates_and_derivatives_are_consistent():
    rng = np.random.default_rng(3)
    w = np.cumsum(rng.normal(size=(10, 3)), axis=0)
    p = ft.SplinePath(w)
    assert np.allclose(p(p.knots_s), w, atol=1e-12)   # interpolation, round-off only
    _fd_check(p, np.linspace(0.01, 0.99, 37))


def test_end_clustered_path_derivatives_and_contact():
    base = ft.SplinePath(np.column_stack([np.linspace(0, 1, 9) ** 2, np.sin(np.linspace(0, 2, 9))]))
    for order in (2, 3, 4):
        p = ft.EndClusteredPath(base, order)
        _fd_check(p, np.linspace(0.01, 0.99, 31))
        ends = np.array([0.0, 1.0])
        for k in range(1, order):                    # q~^(k) = 0 at the ends for k < p
            assert np.abs(p(ends, k)).max() < 1e-10
        assert np.allclose(p(ends), base(ends), atol=1e-14)   # phi(0) = 0, phi(1) = 1 exactly


def test_cartesian_path_reaches_its_points(get_case):
    robot = get_case("qb-2dof").robot
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId("Tip")
    qs = np.column_stack([np.linspace(-0.7, 0.7, 9), np.linspace(0.9, 0.3, 9)])
    pts = []
    for q in qs:
        pin.framesForwardKinematics(model, data, q)
        pts.append(data.oMf[fid].translation.copy())
    cp = ft.CartesianPath(robot, "Tip", points=np.array(pts), q_init=qs[0] + 0.05,
                          axes=(0, 1))
    # each IK solution reproduces its Cartesian point (IK tolerance 1e-10 m)
    for q, p in zip(cp.joint_waypoints, pts):
        pin.framesForwardKinematics(model, data, q)
        assert np.linalg.norm((data.oMf[fid].translation - p)[:2]) < 1e-9
    assert cp(np.array([0.0, 0.5, 1.0]), 4).shape == (3, 2)


def test_ik_failure_names_the_point(get_case):
    robot = get_case("qb-2dof").robot
    with pytest.raises(IKError, match="point 1 of 2"):
        ft.CartesianPath(robot, "Tip", points=[[0.2, 0.0, 0.18], [5.0, 5.0, 0.18]],
                         q_init=[0.1, 0.4], axes=(0, 1), max_iter=50)


@pytest.mark.parametrize("kwargs,field,match", [
    (dict(stiffness=[1.0], motor_inertia=[1.0, 1.0]), "stiffness", "expected 2 values"),
    (dict(stiffness=[1.0, -2.0], motor_inertia=[1.0, 1.0]), "stiffness", "J2"),
    (dict(stiffness=[1.0, 2.0], motor_inertia=[0.0, 1.0]), "motor_inertia", "J1"),
    (dict(stiffness=[1.0, np.nan], motor_inertia=[1.0, 1.0]), "stiffness", "not finite"),
])
def test_bad_stiffness_and_inertia(kwargs, field, match):
    with pytest.raises(InvalidInputError, match=match) as ei:
        ft.Robot.from_example_robot_data("asr_twodof_description/urdf/TwoDofs.urdf", **kwargs)
    assert ei.value.field == field


def test_bad_robot_sources(tmp_path):
    with pytest.raises(RobotModelError, match="unknown built-in robot.*qb-3dof"):
        ft.load_robot("qb-3dof")
    with pytest.raises(RobotModelError, match="file not found"):
        ft.Robot.from_urdf(tmp_path / "none.urdf", 1.0, 1.0)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>")
    with pytest.raises(RobotModelError, match="cannot parse URDF"):
        ft.Robot.from_urdf(bad, 1.0, 1.0)
    with pytest.raises(RobotModelError, match="no such joint.*finger"):
        ft.Robot.from_example_robot_data("panda_description/urdf/panda.urdf", 1.0, 1.0,
                                         locked_joints=["finger"])


def test_bad_paths():
    with pytest.raises(PathError, match="at least 8 waypoints"):
        ft.SplinePath(np.zeros((5, 2)) + np.arange(5)[:, None])
    w = np.cumsum(np.ones((9, 2)), axis=0)
    w[4, 1] = np.inf
    with pytest.raises(PathError, match="waypoint 4 is not finite") as ei:
        ft.SplinePath(w)
    assert ei.value.joint == 1
    p = ft.StraightPath([0.0, 0.0], [1.0, 1.0])
    with pytest.raises(PathError, match=r"outside \[0, 1\]"):
        p(np.array([0.5, 1.2]))
    with pytest.raises(PathError, match="order"):
        p(np.array([0.5]), 5)
    with pytest.raises(PathError, match="coincide"):
        ft.StraightPath([0.0, 1.0], [0.0, 1.0])
    with pytest.raises(PathError, match="expected 2 columns"):
        ft.StraightPath([0.0, 1.0], [0.0, 1.0, 2.0])


def test_plan_input_errors(get_case):
    c = get_case("qb-2dof")
    with pytest.raises(PathError, match="path has 3 joints"):
        ft.plan(c.robot, ft.StraightPath([0, 0, 0], [1, 1, 1]), c.bounds, "ed")
    with pytest.raises(InvalidInputError, match="unknown method"):
        ft.plan(c.robot, c.path, c.bounds, "fast")
    with pytest.raises(InvalidInputError, match="bounds.link_jerk.*needs this bound"):
        ft.plan(c.robot, c.path, ft.Bounds(link_velocity=ft.Bound.symmetric(1.0),
                                           link_acceleration=ft.Bound.symmetric(1.0)), "ic")
    bad = ft.Bounds.from_mapping({"link_velocity": [6.0, np.nan], "link_acceleration": 50.0,
                                  "motor_torque": 3.0})
    with pytest.raises(InvalidInputError, match=r"link_velocity.lower \(joint J2\): bound is NaN"):
        ft.plan(c.robot, c.path, bad, "r")
    with pytest.raises(InvalidInputError, match="unknown quantity"):
        ft.Bounds.from_mapping({"motor_speed": 1.0})
    with pytest.raises(InvalidInputError, match="grid"):
        ft.plan(c.robot, c.path, c.bounds, "r", options=ft.PlanOptions(grid=3))


def test_more_plan_input_errors(get_case):
    c = get_case("qb-2dof")
    inf = ft.Bounds(**{**c.bounds.__dict__, "link_velocity": ft.Bound([-np.inf, -6.0], [6.0, 6.0])})
    with pytest.raises(InvalidInputError, match=r"link_velocity.lower \(joint J1\): bound is infinite"):
        ft.plan(c.robot, c.path, inf, "r")
    with pytest.raises(InvalidInputError, match="refinements"):
        ft.plan(c.robot, c.path, c.bounds, "r", options=ft.PlanOptions(refinements=-1))
    with pytest.raises(InvalidInputError, match="plan.ipopt.*no_such_option"):
        ft.plan(c.robot, c.path, c.bounds, "r", options=ft.PlanOptions(ipopt={"no_such_option": 1}))


def test_the_retimings_horner_is_numpys_polynomial_to_the_bit():
    # the re-timing's maps are evaluated by our Horner loop instead of numpy's Polynomial
    # call (its per-call domain map and set-up): the same operations in the same order, so
    # the same values exactly, at every contact order, for ends at rest and in motion
    from numpy.polynomial import Polynomial
    from flextopp.path.retiming import _maps
    x = np.random.default_rng(3).uniform(0.0, 1.0, 2000)
    for order in (1, 2, 3, 4):
        for start, end in (((), ()), ((0.3, 0.1), ()), ((), (0.2,)),
                           ((0.5, -0.2, 0.1), (0.1, 0.3))):
            derivs, rev = _maps(order, start, end)
            for h in derivs + [rev]:
                assert np.array_equal(Polynomial(h.coef)(x), h(x))
                assert float(Polynomial(h.coef)(0.37)) == h(0.37)
