"""Joint trajectories from files, as waypoints to re-time: a JointTrajectory YAML (ROS 2 or
ROS 1 fields; a FollowJointTrajectory goal's ``trajectory`` too), a rosbag2 topic of
``trajectory_msgs/msg/JointTrajectory`` (the ``ros`` extra), or a CSV whose header names the
joints (a ``t``/``time`` column is ignored; of a flextopp CSV its link angles ``q:<joint>``).  Only the positions are read: the timing is
what flextopp plans."""

from __future__ import annotations

import csv
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from ..errors import InvalidInputError, import_extra

__all__ = ["read_waypoints"]

_TIME_COLUMNS = {"t", "time", "time_from_start"}


def read_waypoints(path: str | FsPath, *, topic: str | None = None
                   ) -> tuple[list[str], np.ndarray]:
    """(joint names, positions (waypoints x joints)) of the joint trajectory in ``path``:
    a ``.yaml``/``.yml`` message, a rosbag2 (its folder, or its ``.mcap``/``.db3``; the
    first message on ``topic``, or on its only JointTrajectory topic) or a ``.csv``."""
    p = FsPath(path)
    if not p.exists() and p.suffix.lower() in (".mcap", ".db3") and p.with_suffix("").is_dir():
        p = p.with_suffix("")          # the name given to --out: the bag is its folder
    if not p.exists():
        raise InvalidInputError("trajectory", "file not found", value=str(p))
    ext = p.suffix.lower()
    if p.is_dir() or ext in (".mcap", ".db3"):
        names, pos = _from_bag(p if p.is_dir() else p.parent, topic)
    elif ext in (".yaml", ".yml"):
        names, pos = _from_yaml(p)
    elif ext == ".csv":
        names, pos = _from_csv(p)
    else:
        raise InvalidInputError("trajectory", "expected a JointTrajectory .yaml, a rosbag2 "
                                "(.mcap, .db3 or its folder) or a .csv of waypoints",
                                value=str(p))
    try:
        arr = np.asarray(pos, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError("trajectory", "the positions are not rows of numbers of "
                                "one length", value=str(p)) from None
    if arr.ndim != 2 or arr.shape[1] != len(names) or arr.shape[0] < 2:
        raise InvalidInputError("trajectory", f"expected at least 2 waypoints of "
                                f"{len(names)} positions each", value=list(arr.shape))
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        k, j = bad[0]
        raise InvalidInputError("trajectory", f"waypoint {int(k)} is not finite",
                                joint=names[int(j)], value=float(arr[k, j]))
    return list(names), arr


def _from_yaml(p: FsPath) -> tuple[list[str], list[list[float]]]:
    yaml = import_extra("yaml", "a JointTrajectory YAML", "ros")
    try:
        msg = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InvalidInputError("trajectory", f"not valid YAML: {exc}", value=str(p)) from None
    if isinstance(msg, dict) and "trajectory" in msg:       # a FollowJointTrajectory goal
        msg = msg["trajectory"]
    if not isinstance(msg, dict) or "joint_names" not in msg or "points" not in msg:
        raise InvalidInputError("trajectory", "expected a JointTrajectory (joint_names, "
                                "points)", value=str(p))
    try:
        pos = [list(pt["positions"]) for pt in msg["points"]]
    except (TypeError, KeyError):
        raise InvalidInputError("trajectory.points", "every point needs its positions",
                                value=str(p)) from None
    return [str(n) for n in msg["joint_names"]], pos


def _from_csv(p: FsPath) -> tuple[list[str], list[list[float]]]:
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InvalidInputError("trajectory", f"not a UTF-8 CSV: {exc}", value=str(p)) from None
    if not rows:
        raise InvalidInputError("trajectory", "empty CSV", value=str(p))
    head = [h.strip() for h in rows[0]]
    link = [i for i, h in enumerate(head) if h.startswith("q:")]
    if link:            # a flextopp CSV: its link angles q:<joint> [unit] are the waypoints
        keep = link
        head = [h[2:].rsplit(" [", 1)[0] if h.startswith("q:") else h for h in head]
    else:
        keep = [i for i, h in enumerate(head)
                if h.lower().rsplit(" [", 1)[0] not in _TIME_COLUMNS]
    out = []
    for line, r in enumerate(rows[1:], start=2):
        try:
            out.append([float(r[i]) for i in keep])
        except (ValueError, IndexError):
            raise InvalidInputError("trajectory", f"line {line}: expected {len(head)} numbers",
                                    value=r) from None
    return [head[i] for i in keep], out


def _from_bag(folder: FsPath, topic: str | None) -> tuple[list[str], Any]:
    rb = import_extra("rosbags.rosbag2", "reading a rosbag2", "ros")
    ts = import_extra("rosbags.typesys", "reading a rosbag2", "ros")
    store = ts.get_typestore(ts.Stores.ROS2_HUMBLE)
    want = "trajectory_msgs/msg/JointTrajectory"
    try:
        with rb.Reader(folder) as reader:
            conns = [c for c in reader.connections if c.msgtype == want]
            topics = sorted({c.topic for c in conns})
            if topic is None:
                if len(topics) != 1:
                    raise InvalidInputError("--topic", f"the bag has {len(topics)} "
                                            f"JointTrajectory topics; name one", value=topics)
                topic = topics[0]
            chosen = [c for c in conns if c.topic == topic]
            if not chosen:
                raise InvalidInputError("--topic", f"no JointTrajectory topic of that name; "
                                        f"the bag has {topics}", value=topic)
            for conn, _, raw in reader.messages(connections=chosen):
                msg = store.deserialize_cdr(raw, conn.msgtype)
                return list(msg.joint_names), [np.asarray(pt.positions) for pt in msg.points]
    except InvalidInputError:
        raise
    except Exception as exc:        # rosbags' ReaderError, its storages' own errors
        raise InvalidInputError("trajectory", f"cannot read the bag: {exc}",
                                value=str(folder)) from None
    raise InvalidInputError("--topic", "no message on that topic", value=topic)
