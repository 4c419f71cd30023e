"""rosbag2 files of a plan (the ``ros`` extra): written by the real command line (MCAP and
sqlite3 storage), read back with ``rosbags`` and every message compared with the plan's
sampled trajectory; a bag folder that exists is refused before planning."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import flextopp as ft

rosbag2 = pytest.importorskip("rosbags.rosbag2")
typesys = pytest.importorskip("rosbags.typesys")


def flextopp_plan(*args: str, cwd) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "flextopp", "plan", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def read_bag(folder) -> dict[str, list]:
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    out: dict[str, list] = {}
    with rosbag2.Reader(folder) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    return out


@pytest.mark.parametrize("robot,ext", [("qb-2dof", "mcap"), ("qbmove-2dof", "db3")])
def test_bag_read_back_is_the_plan(tmp_path, robot, ext):
    r = flextopp_plan("--robot", robot, "--method", "ed", "--rate", "250",
                      "--out", f"run.{ext}", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "run"
    assert (folder / "metadata.yaml").is_file() and (folder / f"run.{ext}").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temporary
    msgs = read_bag(folder)
    assert sorted(msgs) == ["/flextopp/link_trajectory", "/flextopp/motor_trajectory"]
    c = ft.load_case(robot)
    tr = ft.plan(c.robot, c.path, c.bounds, "ed").sample(250.0)
    motor, = msgs["/flextopp/motor_trajectory"]
    link, = msgs["/flextopp/link_trajectory"]
    assert motor.joint_names == ([f"{j}_motor" for j in ("J1", "J2")] if robot == "qb-2dof"
                                 else ["J1_motor1", "J1_motor2", "J2_motor1", "J2_motor2"])
    assert link.joint_names == ["J1", "J2"]
    assert len(motor.points) == len(link.points) == tr.t.size
    sig = tr.signals
    for k, (pm, pl) in enumerate(zip(motor.points, link.points)):
        t = pm.time_from_start.sec + 1e-9 * pm.time_from_start.nanosec
        assert t == pytest.approx(tr.t[k], abs=1e-9)     # nanosecond resolution
        # the same plan in another process: the same numbers to the last bit (float64
        # in CDR, the same deterministic computation)
        np.testing.assert_array_equal(pm.positions, sig["motor_angle"][k])
        np.testing.assert_array_equal(pm.velocities, sig["motor_velocity"][k])
        np.testing.assert_array_equal(pm.accelerations, sig["motor_acceleration"][k])
        np.testing.assert_array_equal(pm.effort, sig["motor_torque"][k])
        np.testing.assert_array_equal(pl.positions, tr.q[k])
        np.testing.assert_array_equal(pl.velocities, sig["link_velocity"][k])
        assert pl.effort.size == 0


def test_an_existing_bag_folder_is_refused_before_planning(tmp_path):
    (tmp_path / "run").mkdir()
    r = flextopp_plan("--robot", "qb-2dof", "--method", "ed", "--out", "run.mcap",
                      cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "output.bag: the bag folder 'run' exists" in r.stderr
    assert "planning" not in r.stderr            # nothing was planned
