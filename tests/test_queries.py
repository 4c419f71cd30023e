"""Queries of a plan at any time and its ROS 2 trajectory message: plan.at_time against the
plan's own path state (another computation of s(t)), against finite differences of its own
positions in time, and the JointTrajectory YAML read back by a YAML parser."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import flextopp as ft


@pytest.fixture(scope="module")
def plans():
    out = {}
    for name in ("qb-2dof", "qbmove-2dof"):
        c = ft.load_case(name)
        out[name] = ft.plan(c.robot, c.path, c.bounds, "ed")
    return out


@pytest.mark.parametrize("name", ["qb-2dof", "qbmove-2dof"])
def test_at_time_is_the_motion_at_that_time(plans, name):
    p = plans[name]
    T = p.duration
    t = np.array([0.0, 0.123456, 0.5 * T, T - 1e-3, T])
    q = p.at_time(t)
    assert q.t.shape == (5,) and q.q.shape == (5, 2)
    assert q.signals["motor_angle"].shape == (5, p.robot.motor_joints.size)
    # s, s_dot, s_ddot against the plan's path state at those times (plan_state_at: its
    # own inversion of t(u)); both invert a monotone t(u) to round-off
    for k, tk in enumerate(t):
        st = p.state_at(float(tk))
        assert q.s[k] == pytest.approx(st.s, abs=1e-12)
        assert q.s_dot[k] == pytest.approx(st.s_dot, rel=1e-9, abs=1e-12)
        assert q.s_ddot[k] == pytest.approx(st.s_ddot, rel=1e-9, abs=1e-9)
    # a scalar time gives one row, the same as the array's
    one = p.at_time(float(t[1]))
    np.testing.assert_array_equal(one.signals["motor_torque"][0], q.signals["motor_torque"][1])


@pytest.mark.parametrize("name", ["qb-2dof", "qbmove-2dof"])
def test_at_time_between_samples_is_consistent_in_time(plans, name):
    # the velocities are the time derivatives of the positions at any time (central
    # differences with h = 1e-5 s: O(h^2 x''') ~ 1e-8 relative, round-off 1e-16/h ~ 1e-11)
    p = plans[name]
    t = np.linspace(0.05, p.duration - 0.05, 7) + 1.234e-4      # not on any sample grid
    h = 1e-5
    mid, fwd, bwd = p.at_time(t), p.at_time(t + h), p.at_time(t - h)
    for pos, vel in (("q", "link_velocity"), ("motor_angle", "motor_velocity")):
        get = (lambda tr: tr.q) if pos == "q" else (lambda tr: tr.signals[pos])
        fd = (get(fwd) - get(bwd)) / (2 * h)
        np.testing.assert_allclose(fd, mid.signals[vel], rtol=1e-6,
                                   atol=1e-6 * np.abs(mid.signals[vel]).max())


def test_at_time_outside_the_motion_is_an_error(plans):
    p = plans["qb-2dof"]
    for bad in (-0.01, p.duration * 1.001, float("nan")):
        with pytest.raises(ft.InvalidInputError) as err:
            p.at_time(bad)
        assert err.value.field == "t"
    # round-off beyond T is its end
    assert p.at_time(p.duration * (1 + 1e-14)).s[0] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("name", ["qb-2dof", "qbmove-2dof"])
def test_joint_trajectory_yaml_is_ros2s(tmp_path, plans, name):
    p = plans[name]
    tr = p.sample(200.0)
    f = tmp_path / "traj.yaml"
    tr.to_joint_trajectory_yaml(f)
    msg = yaml.safe_load(f.read_text())
    assert msg["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    want = (["J1_motor", "J2_motor"] if name == "qb-2dof" else
            ["J1_motor1", "J1_motor2", "J2_motor1", "J2_motor2"])
    assert msg["joint_names"] == want
    pts = msg["points"]
    assert len(pts) == tr.t.size
    for k in (0, len(pts) // 2, len(pts) - 1):
        d = pts[k]["time_from_start"]
        assert set(d) == {"sec", "nanosec"} and 0 <= d["nanosec"] < 10**9
        assert d["sec"] + 1e-9 * d["nanosec"] == pytest.approx(tr.t[k], abs=1e-9)
        # printed with 10 significant digits
        np.testing.assert_allclose(pts[k]["positions"], tr.signals["motor_angle"][k],
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(pts[k]["effort"], tr.signals["motor_torque"][k],
                                   rtol=1e-9, atol=1e-12)
    # the link side and ROS 1's field names on request
    tr.to_joint_trajectory_yaml(f, motor=False, ros1=True, frame_id="base")
    msg = yaml.safe_load(f.read_text())
    assert msg["header"] == {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": "base"}
    assert msg["joint_names"] == ["J1", "J2"] and msg["points"][0]["effort"] == []
    assert set(msg["points"][-1]["time_from_start"]) == {"secs", "nsecs"}


def test_npz_carries_what_it_is_of_and_reprs_are_short(tmp_path, plans):
    import json
    p = plans["qbmove-2dof"]
    tr = p.sample(1000.0)
    f = tmp_path / "t.npz"
    tr.to_npz(f)
    with np.load(f) as z:                       # no pickle needed
        meta = json.loads(str(z["metadata"]))
        assert z["theta_1_m2"].shape == tr.t.shape
    assert meta["robot"] == "qbmove-2dof" and meta["method"] == "ED"
    assert meta["duration"] == p.duration and meta["motors"] == p.robot.motor_names
    assert meta["bounds"]["motor_torque"]["upper"] == [3.0, 3.0]
    assert meta["springs"][0] == {"law": "vsa", "k": 0.0019, "a": 8.9992,
                                  "preset": p.robot.springs[0].preset}
    assert meta["units"]["motor_torque"] == "N*m"
    # a sampled trajectory's repr is a line, not its arrays; str(plan) is its summary
    assert len(repr(tr)) < 400 and "samples" in repr(tr)
    assert repr(p).startswith("Plan(ED on qbmove-2dof: optimal, T = 0.705")
    assert str(p) == p.summary()


def test_follow_joint_trajectory_goal_from_the_command_line(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "flextopp", "plan", "--robot", "qb-2dof",
                        "--method", "ed", "--rate", "100", "--goal", "goal.yaml",
                        "--yaml", "traj.yaml"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    goal = yaml.safe_load((tmp_path / "goal.yaml").read_text())
    traj = yaml.safe_load((tmp_path / "traj.yaml").read_text())
    # control_msgs/action/FollowJointTrajectory's goal: the trajectory message itself, the
    # controller's own tolerances, a zero goal time tolerance
    assert set(goal) == {"trajectory", "path_tolerance", "goal_tolerance",
                         "goal_time_tolerance"}
    assert goal["trajectory"] == traj
    assert goal["goal_time_tolerance"] == {"sec": 0, "nanosec": 0}
    assert goal["trajectory"]["joint_names"] == ["J1_motor", "J2_motor"]


def test_motor_suffix_and_ros1_from_the_command_line(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "flextopp", "plan", "--robot", "qbmove-2dof",
                        "--rate", "50", "--yaml", "t.yaml", "--ros1", "--motor-suffix", "_m"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    msg = yaml.safe_load((tmp_path / "t.yaml").read_text())
    assert msg["joint_names"] == ["J1_m1", "J1_m2", "J2_m1", "J2_m2"]
    assert set(msg["points"][0]["time_from_start"]) == {"secs", "nsecs"}
    r = subprocess.run([sys.executable, "-m", "flextopp", "plan", "--yaml", "t.yaml",
                        "--motor-suffix", "/motor"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2 and "output.motor_suffix" in r.stderr
    assert "Traceback" not in r.stderr
