"""A plan's trajectory as a rosbag2 (MCAP or sqlite3 storage), written by ``rosbags`` (the
``ros`` extra): one ``trajectory_msgs/msg/JointTrajectory`` per side, the motor references
on :data:`MOTOR_TOPIC` (motor angles, velocities, accelerations, the motor torque as effort;
one column per motor) and the link motion on :data:`LINK_TOPIC`, with the names and fields
of :func:`flextopp.io.export.write_joint_trajectory_yaml` (ROS 2 Humble's message types).
``ros2 bag play`` publishes them; ``rosbags`` reads them back."""

from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ..errors import InvalidInputError, import_extra
from ..result import SampledTrajectory
from .export import ros_joint_names

__all__ = ["write_rosbag", "MOTOR_TOPIC", "LINK_TOPIC", "STORAGES", "MSGTYPE"]

MOTOR_TOPIC = "/flextopp/motor_trajectory"
LINK_TOPIC = "/flextopp/link_trajectory"
MSGTYPE = "trajectory_msgs/msg/JointTrajectory"
#: the bag's storage by the file extension of ``--out``
STORAGES = {".mcap": "mcap", ".db3": "sqlite3"}


def _messages(traj: SampledTrajectory, types: Any, motor_suffix: str
              ) -> list[tuple[str, Any]]:
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    Duration = types["builtin_interfaces/msg/Duration"]
    Point, Trajectory = types["trajectory_msgs/msg/JointTrajectoryPoint"], types[MSGTYPE]

    def stamp(t: float) -> Any:
        sec = int(np.floor(t))
        nsec = int(round((t - sec) * 1e9))
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        return Duration(sec=sec, nanosec=nsec)

    sig = traj.signals
    sides = (
        (MOTOR_TOPIC, True, sig["motor_angle"], sig["motor_velocity"],
         sig["motor_acceleration"], sig["motor_torque"]),
        (LINK_TOPIC, False, traj.q, sig["link_velocity"], sig["link_acceleration"], None))
    out = []
    for topic, motor, pos, vel, acc, eff in sides:
        points = [Point(positions=np.ascontiguousarray(pos[k], dtype=np.float64),
                        velocities=np.ascontiguousarray(vel[k], dtype=np.float64),
                        accelerations=np.ascontiguousarray(acc[k], dtype=np.float64),
                        effort=(np.zeros(0) if eff is None
                                else np.ascontiguousarray(eff[k], dtype=np.float64)),
                        time_from_start=stamp(float(t)))
                  for k, t in enumerate(traj.t)]
        out.append((topic, Trajectory(
            header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""),
            joint_names=ros_joint_names(traj, motor=motor, motor_suffix=motor_suffix),
            points=points)))
    return out


def write_rosbag(traj: SampledTrajectory, folder: str | FsPath, *, storage: str = "mcap",
                 motor_suffix: str = "_motor") -> FsPath:
    """Write the rosbag2 ``folder`` (created; it must not exist) with ``storage`` "mcap" or
    "sqlite3": one JointTrajectory message per side, at bag time 0.  Returns the folder."""
    rb = import_extra("rosbags.rosbag2", "a rosbag2 file (.mcap, .db3)", "ros")
    ts_mod = import_extra("rosbags.typesys", "a rosbag2 file (.mcap, .db3)", "ros")
    if storage not in ("mcap", "sqlite3"):
        raise InvalidInputError("storage", "use 'mcap' or 'sqlite3'", value=storage)
    folder = FsPath(folder)
    if folder.exists():
        raise InvalidInputError("output.bag", "the bag folder exists; remove it or choose "
                                "another name", value=str(folder))
    store = ts_mod.get_typestore(ts_mod.Stores.ROS2_HUMBLE)
    plugin = rb.StoragePlugin.MCAP if storage == "mcap" else rb.StoragePlugin.SQLITE3
    with rb.Writer(folder, version=9, storage_plugin=plugin) as writer:
        for topic, msg in _messages(traj, store.types, motor_suffix):
            conn = writer.add_connection(topic, MSGTYPE, typestore=store)
            writer.write(conn, 0, store.serialize_cdr(msg, MSGTYPE))
    return folder
