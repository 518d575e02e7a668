"""rosbag2 logs for ``isli fit`` and ``isli hil``: robot poses and commands read from (and written to) a
ROS 2 bag without ROS, through the ``rosbags`` package (the ``ros`` extra: ``pip install -e ".[ros]"``);
``write_messages`` records messages already serialised, as ``isli hil`` received them over DDS.

The user names topics, not types: each topic's message type is read from the bag's metadata.

Poses (``--pose-topic``), metres in the arena's frame, the heading from the orientation quaternion:

    one topic of geometry_msgs/msg/PoseArray      pose i of every message is robot i (``isli hil``'s
                                                  /mocap/poses: the swarm 0 .. N-1, the prober N)
    a pattern with {i} of geometry_msgs/msg/PoseStamped   one topic per robot, {i} its index (0, 1, ...)
    one topic of geometry_msgs/msg/PoseStamped    a single robot, robot 0

Commands (``--command-topic``), one per control period:

    geometry_msgs/msg/AccelStamped   accel.linear.x, .y, m/s^2, world frame (the env's command)
    geometry_msgs/msg/Twist          linear.x forward, linear.y left, m/s, body frame (``isli hil``'s
                                     and ``isli serve``'s /cmd_vel); angular.z is not read (every robot
    geometry_msgs/msg/TwistStamped   model holds heading 0): turned to the world frame by the robot's
                                     logged yaw, interpolated to the command's time

A pattern with {i} gives robot i's commands; a topic without it commands one robot, ``command_robot``
(``--command-robot``, default the last pose row: the prober, as ``isli hil`` records it). The other robots'
commands are not in the bag (in a hil bag the swarm ran its own flocking controller), so their rows are
flagged uncommanded (``commanded``) and ``evaluation.sysid.read_log`` fits the commanded robots only.

Defaults, where unambiguous: poses from the bag's one PoseArray topic, else ``POSE_TOPIC``; commands from
``COMMAND_TOPIC`` where it matches, else from the bag's one topic of a command type (``COMMAND_TYPES``).

Times are header stamps; a Twist has none, so its time is the bag's record time (``isli hil``: the sim time
it arrived at). The log is resampled to the control step ``ctrl_dt``, from the first time every robot has
a fix to the last: positions linearly interpolated between fixes, and the command held from its stamp
until the next (zero before a robot's first), as a robot holds the last command it got; a command that
arrives within a step counts from the next control step on. ``read_bag`` gives world-frame commands of
the kind the bag holds ("acceleration" or "velocity"); ``evaluation.sysid.read_log`` turns velocities
into the accelerations the fit's simulator takes.
"""

from __future__ import annotations

import re
import sqlite3
import struct
from typing import Any

import numpy as np

POSE_TOPIC = "/robot{i}/pose"
COMMAND_TOPIC = "/robot{i}/cmd_accel"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
POSE_ARRAY_TYPE = "geometry_msgs/msg/PoseArray"
COMMAND_TYPE = "geometry_msgs/msg/AccelStamped"
TWIST_TYPE = "geometry_msgs/msg/Twist"
TWIST_STAMPED_TYPE = "geometry_msgs/msg/TwistStamped"
COMMAND_TYPES = {COMMAND_TYPE: "acceleration", TWIST_TYPE: "velocity", TWIST_STAMPED_TYPE: "velocity"}


def _rosbags():
    try:
        from rosbags.rosbag2 import Reader, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ValueError("a rosbag2 log needs the rosbags package: pip install -e \".[ros]\"") from None
    return Reader, Writer, get_typestore(Stores.ROS2_HUMBLE)


def _broken() -> tuple[type[BaseException], ...]:
    """What reading a damaged bag raises: rosbags' own error (a missing or malformed metadata.yaml or
    storage file), a missing file, metadata that is not UTF-8, a storage file cut short (sqlite), and a
    message whose CDR bytes end early."""
    try:
        from rosbags.rosbag2 import ReaderError
    except ImportError:  # no bag is read without rosbags: ``_rosbags`` says so before anything is caught
        return OSError, UnicodeDecodeError, sqlite3.Error, struct.error, IndexError
    return ReaderError, OSError, UnicodeDecodeError, sqlite3.Error, struct.error, IndexError


def _robots(topics: list[str], pattern: str) -> dict[int, str]:
    regex = re.compile("^" + re.escape(pattern).replace(re.escape("{i}"), r"(\d+)") + "$")
    return {int(m.group(1)): t for t in topics if (m := regex.match(t))}


def yaw_of(q: Any) -> float:
    """The heading (rad, about +z) of a quaternion with fields x, y, z, w."""
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def body_to_world(u: np.ndarray, v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(forward, left) of robots heading ``yaw`` (rad) -> world-frame (..., 2), as deploy/serve.to_world."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * u - s * v, s * u + c * v], axis=-1)


def read_bag(path: str, ctrl_dt: float, pose_topic: str | None = None, command_topic: str | None = None,
             command_robot: int | None = None) -> dict[str, Any]:
    """The bag at ``path`` (a rosbag2 folder) at the control step: {"t" (T,), "positions" (T, R, 2),
    "commands" (T, R, 2) world frame, zero for an uncommanded robot, "commanded" (R,) bool, "kind"
    ("acceleration" or "velocity")}. Topics None take the defaults (module docstring). ValueError naming
    the flag where a named topic is absent or of a type not read here, or ``command_robot`` is no pose
    row; naming the bag where a default finds no topic or several, robots are numbered with gaps, a
    PoseArray changes length, or it is no readable bag (``_broken``)."""
    try:
        return _read(path, ctrl_dt, pose_topic, command_topic, command_robot)
    except _broken() as e:  # on one line: a YAML parser's message spans several
        why = " ".join(str(e).split())
        raise ValueError(f"log {path}: not a readable rosbag2 folder ({type(e).__name__}: {why})") from None


def _pose_topics(path: str, topics: dict[str, str], named: str | None) -> dict[int, str] | str:
    """Robot index -> its PoseStamped topic, or the one PoseArray topic; ValueError as ``read_bag``."""
    if named is None:
        arrays = sorted(t for t, kind in topics.items() if kind == POSE_ARRAY_TYPE)
        if len(arrays) > 1:
            raise ValueError(f"log {path}: {len(arrays)} PoseArray topics {arrays}: name one with "
                             "--pose-topic")
        if arrays:
            return arrays[0]
        found = _robots(list(topics), POSE_TOPIC)
        if not found:
            raise ValueError(f"log {path}: no pose topic (no PoseArray topic, none matches {POSE_TOPIC!r}): "
                             f"name one with --pose-topic (topics: {sorted(topics)})")
        flag = f"log {path}: pose topics {POSE_TOPIC!r}"
    elif "{i}" in named:
        found = _robots(list(topics), named)
        flag = f"--pose-topic {named!r}"
        if not found:
            raise ValueError(f"{flag}: no topic matches it in log {path} (topics: {sorted(topics)})")
    else:
        if named not in topics:
            raise ValueError(f"--pose-topic {named!r}: no such topic in log {path} (topics: "
                             f"{sorted(topics)})")
        if topics[named] == POSE_ARRAY_TYPE:
            return named
        found, flag = {0: named}, f"--pose-topic {named!r}"
    for topic in found.values():
        if topics[topic] != POSE_TYPE:
            raise ValueError(f"{flag}: topic {topic} carries {topics[topic]}; poses are read from "
                             f"{POSE_TYPE} (a {{i}} pattern, one topic per robot) or {POSE_ARRAY_TYPE}")
    if sorted(found) != list(range(len(found))):
        raise ValueError(f"log {path}: robots numbered {sorted(found)}: expected 0 .. {len(found) - 1}")
    return found


def _command_topics(path: str, topics: dict[str, str], named: str | None,
                    command_robot: int | None, n: int) -> dict[int, str]:
    """Robot index -> its command topic; ValueError as ``read_bag``."""
    if named is None:  # the default: COMMAND_TOPIC where it matches, else the one command-typed topic
        found = _robots(list(topics), COMMAND_TOPIC)
        where = f"log {path}: command topics {COMMAND_TOPIC!r}"
        if not found:
            single = sorted(t for t, kind in topics.items() if kind in COMMAND_TYPES)
            if len(single) != 1:
                raise ValueError(f"log {path}: {len(single)} topics of a command type {single} and none "
                                 f"matches {COMMAND_TOPIC!r}: name one with --command-topic (types "
                                 f"{', '.join(COMMAND_TYPES)})")
            found, where = {None: single[0]}, f"log {path}: command topic {single[0]!r}"
    else:
        where = f"--command-topic {named!r}"
        found = _robots(list(topics), named) if "{i}" in named else {None: named} if named in topics else {}
        if not found:
            raise ValueError(f"{where}: no topic matches it in log {path} (topics: {sorted(topics)})")
    for topic in found.values():
        if topics[topic] not in COMMAND_TYPES:
            raise ValueError(f"{where}: topic {topic} carries {topics[topic]}; commands are read from "
                             f"{', '.join(COMMAND_TYPES)}")
    kinds = sorted({topics[t] for t in found.values()})
    if len({COMMAND_TYPES[k] for k in kinds}) > 1:
        raise ValueError(f"{where}: topics of velocities and of accelerations mixed ({kinds})")
    if None in found:  # one topic, one robot
        robot = n - 1 if command_robot is None else command_robot
        if not 0 <= robot < n:
            raise ValueError(f"--command-robot {command_robot}: no such robot; the poses hold robots "
                             f"0 .. {n - 1}")
        return {robot: found[None]}
    if command_robot is not None:
        raise ValueError(f"--command-robot {command_robot}: only for a command topic without {{i}}; "
                         f"{where.split(': ')[-1]} name their robots")
    beyond = sorted(i for i in found if i >= n)
    if beyond:
        raise ValueError(f"{where}: commands for robot(s) {beyond}, but the poses hold robots 0 .. {n - 1}")
    return found


def _read(path: str, ctrl_dt: float, pose_topic: str | None, command_topic: str | None,
          command_robot: int | None) -> dict[str, Any]:
    reader_cls, _, store = _rosbags()
    with reader_cls(path) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        poses = _pose_topics(path, topics, pose_topic)
        array = isinstance(poses, str)
        pose_of = {poses: None} if array else {t: i for i, t in poses.items()}
        if array:  # the robot count is the PoseArray's length: read its first message
            first = next((store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages(
                connections=[c for c in reader.connections if c.topic == poses])), None)
            if first is None:
                raise ValueError(f"log {path}: topic {poses} holds no message")
            n = len(first.poses)
        else:
            n = len(poses)
        commands = _command_topics(path, topics, command_topic, command_robot, n)
        command_of = {t: i for i, t in commands.items()}
        pose_series: list[list] = [[] for _ in range(n)]  # (stamp, x, y, yaw) per robot
        command_series: list[list] = [[] for _ in range(n)]  # (stamp, x, y) per robot
        wanted = [c for c in reader.connections if c.topic in pose_of or c.topic in command_of]
        for connection, ns, raw in reader.messages(connections=wanted):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            stamp = (ns * 1e-9 if connection.msgtype == TWIST_TYPE
                     else msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            if connection.topic in pose_of:
                group = msg.poses if array else [msg.pose]
                if array and len(group) != n:
                    raise ValueError(f"log {path}: a PoseArray on {poses} of {len(group)} poses, the first "
                                     f"of {n}")
                rows = range(n) if array else [pose_of[connection.topic]]
                for i, p in zip(rows, group, strict=True):
                    pose_series[i].append((stamp, p.position.x, p.position.y, yaw_of(p.orientation)))
            else:
                v = msg.accel.linear if connection.msgtype == COMMAND_TYPE else (
                    msg.linear if connection.msgtype == TWIST_TYPE else msg.twist.linear)
                command_series[command_of[connection.topic]].append((stamp, v.x, v.y))
        kind = COMMAND_TYPES[topics[next(iter(commands.values()))]]
    return _resample(path, pose_series, command_series, sorted(commands), kind, ctrl_dt)


def _resample(path: str, pose_series: list, command_series: list, commanded: list[int], kind: str,
              ctrl_dt: float) -> dict[str, Any]:
    n = len(pose_series)
    pose = [np.array(sorted(p)).reshape(-1, 4) for p in pose_series]
    if any(len(p) < 2 for p in pose):
        raise ValueError(f"log {path}: a robot has fewer than 2 poses")
    start, end = max(p[0, 0] for p in pose), min(p[-1, 0] for p in pose)
    t = start + ctrl_dt * np.arange(int(np.floor((end - start) / ctrl_dt + 1e-9)) + 1)
    positions = np.stack([np.stack([np.interp(t, p[:, 0], p[:, k]) for k in (1, 2)], -1) for p in pose], 1)
    commands = np.zeros_like(positions)
    for i in commanded:
        c = np.array(sorted(command_series[i])).reshape(-1, 3)
        if not len(c):
            continue
        value = c[:, 1:]
        if kind == "velocity":  # body frame -> world, by the yaw at the command's time
            yaw = np.interp(c[:, 0], pose[i][:, 0], np.unwrap(pose[i][:, 3]))
            value = body_to_world(c[:, 1], c[:, 2], yaw)
        last = np.searchsorted(c[:, 0], t + 1e-9, side="right") - 1  # the newest command at t_k
        commands[:, i] = np.where(last[:, None] >= 0, value[np.maximum(last, 0)], 0.0)
    return {"t": t - start, "positions": positions, "commands": commands,
            "commanded": np.isin(np.arange(n), commanded), "kind": kind}


def write_bag(path: str, t: np.ndarray, positions: np.ndarray, commands: np.ndarray,
              pose_topic: str = POSE_TOPIC, command_topic: str = COMMAND_TOPIC,
              command_type: str = COMMAND_TYPE, yaw: np.ndarray | None = None,
              command_robot: int | None = None) -> None:
    """A rosbag2 folder at ``path`` holding ``positions`` and world-frame ``commands`` (T, R, 2) at times
    ``t`` (s), headings ``yaw`` (T, R) rad (default 0), in the forms ``read_bag`` reads: ``pose_topic``
    with {i} one PoseStamped topic per robot, without it one PoseArray; ``command_type`` one of
    ``COMMAND_TYPES`` (a Twist's velocity written in the robot's body frame, recorded at its time);
    ``command_topic`` with {i} one per robot, without it robot ``command_robot``'s only (default the last)."""
    if command_type not in COMMAND_TYPES:
        raise ValueError(f"command_type {command_type!r}: one of {list(COMMAND_TYPES)}")
    _, writer_cls, store = _rosbags()
    types = store.types
    header, stamp = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    vector, point = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Point"]
    quat, pose_t = types["geometry_msgs/msg/Quaternion"], types["geometry_msgs/msg/Pose"]
    n = positions.shape[1]
    yaw = np.zeros(positions.shape[:2]) if yaw is None else yaw
    per_robot = "{i}" in command_topic
    robots = range(n) if per_robot else [n - 1 if command_robot is None else command_robot]
    zero = vector(x=0.0, y=0.0, z=0.0)

    def command(h, i: int, k: int):
        x, y = (float(v) for v in commands[k, i])
        if command_type == COMMAND_TYPE:
            return types[COMMAND_TYPE](header=h, accel=types["geometry_msgs/msg/Accel"](
                linear=vector(x=x, y=y, z=0.0), angular=zero))
        c, s = np.cos(yaw[k, i]), np.sin(yaw[k, i])  # world -> body: R(-yaw)
        twist = types[TWIST_TYPE](linear=vector(x=float(c * x + s * y), y=float(c * y - s * x), z=0.0),
                                  angular=zero)
        return twist if command_type == TWIST_TYPE else types[TWIST_STAMPED_TYPE](header=h, twist=twist)

    with writer_cls(path, version=8) as writer:
        if "{i}" in pose_topic:
            pose_conns = [writer.add_connection(pose_topic.format(i=i), POSE_TYPE, typestore=store)
                          for i in range(n)]
        else:
            pose_conns = [writer.add_connection(pose_topic, POSE_ARRAY_TYPE, typestore=store)]
        cmd_conns = {i: writer.add_connection(command_topic.format(i=i) if per_robot else command_topic,
                                              command_type, typestore=store) for i in robots}
        for k, tk in enumerate(t):
            ns = int(round(tk * 1e9))
            h = header(stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="world")
            poses = [pose_t(position=point(x=float(x), y=float(y), z=0.0),
                            orientation=quat(x=0.0, y=0.0, z=float(np.sin(a / 2)), w=float(np.cos(a / 2))))
                     for (x, y), a in zip(positions[k], yaw[k], strict=True)]
            if "{i}" in pose_topic:
                for conn, p in zip(pose_conns, poses, strict=True):
                    writer.write(conn, ns, store.serialize_cdr(types[POSE_TYPE](header=h, pose=p), POSE_TYPE))
            else:
                msg = types[POSE_ARRAY_TYPE](header=h, poses=poses)
                writer.write(pose_conns[0], ns, store.serialize_cdr(msg, POSE_ARRAY_TYPE))
            for i, conn in cmd_conns.items():
                writer.write(conn, ns, store.serialize_cdr(command(h, i, k), command_type))


def write_messages(path: str, connections: dict[str, str], messages: list[tuple[str, int, bytes]],
                   compress: bool = True) -> None:
    """A rosbag2 folder at ``path`` of already serialised messages: ``connections`` topic -> ROS 2 type
    (``geometry_msgs/msg/Twist``), ``messages`` (topic, time ns, CDR bytes with their encapsulation
    header, as DDS carries them: ros_msgs' ``serialize()``), written in time order. ``compress``: the
    storage file zstd-compressed whole (rosbag2's file compression, which ``ros2 bag`` reads; a 200-step
    ``isli hil`` episode: 30 KB instead of 169 KB)."""
    _, writer_cls, store = _rosbags()
    writer = writer_cls(path, version=8)
    if compress:
        try:  # the same package as _rosbags found
            from rosbags.rosbag2 import CompressionFormat, CompressionMode
        except ImportError:
            raise ValueError("a compressed rosbag2 log needs the rosbags package: "
                             "pip install -e \".[ros]\"") from None
        writer.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    with writer:
        conns = {topic: writer.add_connection(topic, kind, typestore=store)
                 for topic, kind in connections.items()}
        for topic, ns, raw in sorted(messages, key=lambda m: m[1]):
            writer.write(conns[topic], ns, raw)
