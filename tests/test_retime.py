"""Time-parametrizing an existing joint trajectory: ft.retime / retime_plan against
planning the same path directly and against toppra on it, the joints in any order, a plan's
own link trajectory re-timed through the real command line (YAML, rosbag2 topic, CSV), and
names the robot does not have."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import flextopp as ft
from flextopp.errors import InvalidInputError

from oracles import toppra_r


def waypoints(n: int = 12) -> np.ndarray:
    """A curved motion of qb-2dof's two joints (rows: waypoints, columns J1, J2)."""
    s = np.linspace(0.0, 1.0, n)
    return np.stack([-0.6 + 1.2 * s, -0.5 + 1.0 * s + 0.25 * np.sin(np.pi * s)], axis=1)


def test_retime_is_planning_the_spline_through_the_waypoints_in_any_joint_order():
    c = ft.load_case("qb-2dof")
    W = waypoints()
    direct = ft.plan(c.robot, ft.SplinePath(W), c.bounds, "ed")
    # the caller's joints in another order: the same path, the same plan to the last bit
    out = ft.retime("qb-2dof", ["J2", "J1"], W[:, ::-1].tolist(), method="ed", rate=200.0)
    assert out["status"] == "optimal" and out["duration"] == direct.duration
    tr = direct.sample(200.0)
    np.testing.assert_array_equal(np.array(out["positions"]), tr.q[:, ::-1])
    np.testing.assert_array_equal(np.array(out["motor_efforts"]),
                                  tr.signals["motor_torque"])
    assert out["time_from_start"][-1] == pytest.approx(direct.duration, abs=1e-12)
    # plain data: lists all the way down
    assert isinstance(out["positions"][0][0], float)


def test_retime_r_against_toppra_on_the_same_path():
    c = ft.load_case("qb-2dof")
    W = waypoints()
    p = ft.retime_plan("qb-2dof", ["J1", "J2"], W, method="r")
    ref = toppra_r(c.robot, ft.SplinePath(W), c.bounds, 2000, exact=True)
    # toppra at 2000 intervals is within ~1e-4 of its limit, flextopp at N = 150 above it
    # by its discretisation error (T_REL's reason): 5e-4
    assert p.duration == pytest.approx(ref, rel=5e-4)


def test_a_plans_link_trajectory_retimed_from_its_files(tmp_path):
    # the R plan's own link motion, written as YAML, bag and CSV, re-timed by the real
    # command line: the waypoints lie on the straight path, so the spline through them is
    # that path again and T is the plan's (to its discretisation error)
    c = ft.load_case("qb-2dof")
    p = ft.plan(c.robot, c.path, c.bounds, "r")
    tr = p.sample(20.0)
    tr.to_joint_trajectory_yaml(tmp_path / "link.yaml", motor=False)
    header = "t,J2,J1"
    rows = np.column_stack([tr.t, tr.q[:, 1], tr.q[:, 0]])
    np.savetxt(tmp_path / "link.csv", rows, delimiter=",", header=header, comments="")
    r = subprocess.run([sys.executable, "-m", "flextopp", "plan", "--method", "r",
                        "--out", "bag.mcap"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    for src, extra in (("link.yaml", []), ("link.csv", []),
                       ("bag", ["--topic", "/flextopp/link_trajectory"]),
                       ("bag.mcap", ["--topic", "/flextopp/link_trajectory"])):
        r = subprocess.run([sys.executable, "-m", "flextopp", "retime", src, "--method", "r",
                            "--json", *extra], cwd=tmp_path, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, (src, r.stderr)
        import json
        d = json.loads(r.stdout)
        assert d["status"] == "optimal"
        assert d["duration"] == pytest.approx(p.duration, rel=5e-4), src


def test_names_the_robot_lacks_and_too_few_waypoints_are_input_errors(tmp_path):
    W = waypoints()
    with pytest.raises(InvalidInputError, match="did you mean 'J1'") as err:
        ft.retime("qb-2dof", ["j1", "J2"], W.tolist())
    assert err.value.joint == "j1"
    with pytest.raises(InvalidInputError, match="named once .named twice.") as err:
        ft.retime("qb-2dof", ["J1", "J1"], W.tolist())
    assert err.value.joint == "J1"
    with pytest.raises(InvalidInputError, match="3 to 5 waypoints"):
        ft.retime("qb-2dof", ["J1", "J2"], W[:4].tolist())
    # files a user may give: ragged positions, a CSV that is not UTF-8 (input errors)
    from flextopp.io.waypoints import read_waypoints
    (tmp_path / "ragged.yaml").write_text("joint_names: [J1, J2]\npoints:\n"
                                          "  - positions: [0, 1]\n  - positions: [1]\n")
    with pytest.raises(InvalidInputError, match="rows of numbers of one length"):
        read_waypoints(tmp_path / "ragged.yaml")
    (tmp_path / "latin1.csv").write_bytes(b"J1,J2\n0,0\n1,\xe9\n")
    with pytest.raises(InvalidInputError, match="not a UTF-8 CSV"):
        read_waypoints(tmp_path / "latin1.csv")
    # a bag with two JointTrajectory topics needs --topic, named in the error
    r = subprocess.run([sys.executable, "-m", "flextopp", "plan", "--out", "b.mcap"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "flextopp", "retime", "b"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--topic: the bag has 2 JointTrajectory topics" in r.stderr
