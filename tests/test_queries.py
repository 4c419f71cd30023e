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


def test_evaluate_names_what_it_returns(plans):
    p = plans["qbmove-2dof"]
    t = np.array([0.1, 0.37, p.duration])
    got = p.evaluate(t, ["tau_m", "q", "s_dot", ft.Quantity.ELASTIC_DEFLECTION, "preset"])
    ref = p.at_time(t)          # the same computation: evaluate only picks and names it
    np.testing.assert_array_equal(got["tau_m"], ref.signals["motor_torque"])
    np.testing.assert_array_equal(got["q"], ref.q)
    np.testing.assert_array_equal(got["s_dot"], ref.s_dot)
    np.testing.assert_array_equal(got["elastic_deflection"], ref.signals["elastic_deflection"])
    np.testing.assert_allclose(got["preset"][0], [sp.preset for sp in p.robot.springs],
                               rtol=0, atol=0)
    every = p.evaluate(0.2)
    assert {"t", "s", "q", "motor_torque", "link_stiffness", "preset"} <= set(every)
    with pytest.raises(ft.InvalidInputError, match="did you mean 'tau_m'") as ei:
        p.evaluate(0.2, ["tau_mm"])
    assert ei.value.field == "quantities" and ei.value.value == "tau_mm"
    with pytest.raises(ft.InvalidInputError, match="unknown signal"):
        plans["qb-2dof"].evaluate(0.2, ["preset"])      # a linear robot has no preset


@pytest.mark.parametrize("name", ["qb-2dof", "qbmove-2dof"])
def test_extrema_in_time_are_where_the_signal_peaks(plans, name):
    # the time of each dense peak, recomputed independently: the signal at that time from
    # at_time (its own t -> u inversion and fresh 7-point dynamics), normalised by the
    # bound, is the peak the verification found at that s (the dense check's 3-point
    # stencil differs by ~1e-6 relative, flextopp.verify.CHECK_STENCIL)
    p = plans[name]
    rows = p.extrema()
    assert {r["quantity"] for r in rows} == set(p.verification.peaks)
    for r in rows:
        if r["quantity"] not in ("motor_torque", "motor_velocity", "link_acceleration"):
            continue
        at = p.at_time(r["t"])
        assert at.s[0] == pytest.approx(r["s"], abs=1e-9)
        names = ft.core.constraints.column_names(p.robot, r["quantity"])
        i = names.index(r["name"])
        hi = p.bounds.get(r["quantity"]).upper[p.robot.motor_joints[i] if len(names) >
                                               p.robot.n else i]
        assert abs(at.signals[r["quantity"]][0, i]) / hi == pytest.approx(r["peak"], rel=1e-5)


def test_dataframe_csv_and_json_say_what_they_hold(tmp_path, plans):
    import json
    pd = pytest.importorskip("pandas")
    p = plans["qbmove-2dof"]
    tr = p.sample(200.0)
    df = tr.to_dataframe()
    assert df.index.name == "t" and len(df) == tr.t.size
    np.testing.assert_array_equal(df["theta:J1.m2"].to_numpy(), tr.signals["motor_angle"][:, 1])
    assert df.attrs["units"]["tau_m:J2.m1"] == "N*m"
    assert df.attrs["metadata"]["flextopp_version"] == ft.__version__
    f = tmp_path / "t.csv"
    tr.to_csv(f)
    back = pd.read_csv(f)
    assert list(back.columns[:5]) == ["t [s]", "s [1]", "s_dot [1/s]", "s_ddot [1/s^2]",
                                      "q:J1 [rad]"]
    assert "theta_dot:J2.m2 [rad/s]" in back.columns and "k_link:J1 [N*m/rad]" in back.columns
    # the CSV's numbers are the samples' (repr round-trip of floats)
    np.testing.assert_array_equal(back["tau_m:J1.m1 [N*m]"].to_numpy(),
                                  tr.signals["motor_torque"][:, 0])
    d = json.loads(p.to_json())
    assert d["flextopp_version"] == ft.__version__
    assert d["bounds"]["motor_torque"]["upper"] == [3.0, 3.0]


def test_prismatic_joint_columns_are_in_metres_and_newtons(tmp_path):
    # a revolute shoulder and a prismatic extension: the second joint's columns in m, N
    urdf = tmp_path / "rp.urdf"
    inertial = ("<inertial><mass value='1'/><origin xyz='0.2 0 0'/><inertia ixx='0.01' "
                "iyy='0.01' izz='0.01' ixy='0' ixz='0' iyz='0'/></inertial>")
    urdf.write_text(
        "<robot name='rp'><link name='base'/>"
        f"<link name='a'>{inertial}</link><link name='b'>{inertial}</link>"
        "<joint name='shoulder' type='revolute'><parent link='base'/><child link='a'/>"
        "<axis xyz='0 0 1'/><limit lower='-3' upper='3' effort='10' velocity='5'/></joint>"
        "<joint name='slide' type='prismatic'><parent link='a'/><child link='b'/>"
        "<axis xyz='1 0 0'/><limit lower='-1' upper='1' effort='10' velocity='5'/></joint>"
        "</robot>")
    robot = ft.Robot.from_urdf(urdf, [50.0, 500.0], [0.01, 0.05])
    assert robot.prismatic == (False, True)
    b = ft.Bounds(link_velocity=[1.0, 0.5], link_acceleration=[5.0, 2.0])
    p = ft.plan(robot, ft.StraightPath([0.0, 0.0], [0.5, 0.2]), b, "r")
    head = p.sample(100.0).headed_columns()
    assert "q:shoulder [rad]" in head and "q:slide [m]" in head
    assert "tau_m:slide [N]" in head and "q_ddot:slide [m/s^2]" in head
    assert "tau_m:shoulder [N*m]" in head


def test_html_summary_and_figure_legend(plans):
    p = plans["qbmove-2dof"]
    html = p._repr_html_()
    assert f"{p.duration:.6g} s" in html and "<table>" in html
    assert html.count("<tr>") >= 6 + len(p.verification.peaks)
    assert "motor_torque" in html and "J1.m2" in html
    pytest.importorskip("matplotlib")
    from flextopp.io.plots import plan_figure
    fig = plan_figure(p, x="t", rate=200.0)
    fig.draw_without_rendering()                # the constrained layout, as savefig does
    legend = fig.legends[0]
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels[:3] == ["J1.m1", "J1.m2", "J1 bound"]       # per joint, its bound too
    box = legend.get_window_extent()
    for ax in fig.axes:          # the legend is below the panels, over no curve
        assert not box.overlaps(ax.get_window_extent())
    assert fig.axes[0].get_xlabel() == "time t [s]"
    with pytest.raises(ft.InvalidInputError, match="axis"):
        plan_figure(p, x="u")
