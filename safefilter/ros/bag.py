"""Recording the ``safety_filter`` node's inputs and outputs to rosbag2 (MCAP), and reading them back.

:class:`BagRecorder` (the node's ``record_path``) writes odometry, commands and diagnostics with
``rosbags``; :func:`read_bag` reads any rosbag2 bag (MCAP or sqlite3), finding the topics by type and
content (:func:`select_topics`); ``safefilter plot`` (:mod:`safefilter.tools.plot`) draws from it.
``obstacle-sim`` records its run with the same writer; :func:`read_planar_run` reads it back.
Details: docs/ros.md ("Bags and plots").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from safefilter.names import DEFAULT_TOPICS, DIAGNOSTIC_NAME
from safefilter.ros.messages import stamp_seconds, yaw_of

__all__ = ["BagRecorder", "read_bag", "read_planar_run", "read_topics", "select_topics", "bag_topics", "bag_start_ns", "Topic", "TYPES"]

TYPES = {
    "odom": "nav_msgs/msg/Odometry",
    "cmd": "geometry_msgs/msg/Twist",
    "cmd_stamped": "geometry_msgs/msg/TwistStamped",
    "diag": "diagnostic_msgs/msg/DiagnosticArray",
    "scan": "sensor_msgs/msg/LaserScan",
}


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class BagRecorder:
    """An open rosbag2 MCAP bag at ``path`` (which must not exist yet) with ``topics``: topic -> kind
    (a key of :data:`TYPES`). :meth:`for_node` gives the ``safety_filter`` node's four topics."""

    def __init__(self, path, topics: dict):
        from rclpy.serialization import serialize_message
        from rosbags.rosbag2 import StoragePlugin, Writer

        path = Path(path)
        if path.exists():
            raise ValueError(f"record_path {str(path)!r} exists already (a bag is never overwritten)")
        self._serialize = serialize_message
        store = _typestore()
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns = {}
        for topic, kind in topics.items():
            self._conns[topic] = self._writer.add_connection(topic, TYPES[kind], typestore=store)
        self.path = path

    @classmethod
    def for_node(cls, path, *, ego_topic, front_topic, cmd_topic, diagnostics_topic="/diagnostics", cmd_stamped=False):
        topics = {}
        for topic, kind in ((ego_topic, "odom"), (front_topic, "odom"), (cmd_topic, "cmd_stamped" if cmd_stamped else "cmd"),
                            (diagnostics_topic, "diag")):
            topics.setdefault(topic, kind)
        return cls(path, topics)

    def write(self, topic: str, msg, stamp_ns: int):
        """Serialise an rclpy message and append it with timestamp ``stamp_ns``."""
        if self._writer is None:
            return
        self._writer.write(self._conns[topic], int(stamp_ns), self._serialize(msg))

    def write_raw(self, topic: str, data: bytes, stamp_ns: int):
        """Append an already CDR-serialised message (a raw subscription's bytes)."""
        if self._writer is None:
            return
        self._writer.write(self._conns[topic], int(stamp_ns), bytes(data))

    def close(self):
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _diag_values(msg) -> dict:
    out = {}
    for st in msg.status:
        if st.name != DIAGNOSTIC_NAME:
            continue
        out["level"] = int(st.level)
        out["message"] = st.message
        for kv in st.values:
            out[kv.key] = kv.value
    return out


def _float(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def bag_topics(path) -> dict:
    """``{topic: message type}`` of the bag at ``path`` (MCAP or sqlite3)."""
    from rosbags.rosbag2 import Reader

    with Reader(Path(path)) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def bag_start_ns(path) -> int:
    """The time stamp [ns] of the bag's first message (what ``ros2 bag info`` shows as its start)."""
    from rosbags.rosbag2 import Reader

    with Reader(Path(path)) as reader:
        return int(reader.start_time)


def read_topics(path, kinds: dict) -> dict:
    """The messages of some topics as arrays, in one pass: ``kinds`` maps topic -> ``odom|cmd|diag``.

    ``odom``: ``t`` (bag time stamp, s), ``p``, ``v``, ``stamp`` (header, s); ``cmd``: ``t``, ``u``
    (``linear.x``); both also ``t_ns`` (and ``stamp_ns``) in integer nanoseconds, for differences
    of epoch times without the 0.2 us rounding of float seconds (``cmd_stamped``, a
    ``TwistStamped``, gives the same as ``cmd``); ``diag``: ``t`` and ``values`` (one dict per
    message holding a ``safety_filter`` status, see :func:`_diag_values`). A topic absent from
    the bag gives empty arrays.
    """
    from rosbags.rosbag2 import Reader

    store = _typestore()
    rows = {topic: [] for topic in kinds}
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if c.topic in kinds]
        for conn, ts, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            t = ts * 1e-9
            kind = kinds[conn.topic]
            if kind == "odom":
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                rows[conn.topic].append((ts, stamp, msg.pose.pose.position.x, msg.twist.twist.linear.x))
            elif kind in ("cmd", "cmd_stamped"):
                rows[conn.topic].append((ts, (msg.twist if kind == "cmd_stamped" else msg).linear.x))
            else:
                d = _diag_values(msg)
                if d:
                    rows[conn.topic].append((t, d))
    out = {}
    for topic, kind in kinds.items():
        if kind == "odom":
            t_ns = np.array([r[0] for r in rows[topic]], dtype=np.int64)
            stamp_ns = np.array([r[1] for r in rows[topic]], dtype=np.int64)
            pv = np.array([r[2:] for r in rows[topic]], dtype=float).reshape(-1, 2)
            out[topic] = {"t": t_ns * 1e-9, "p": pv[:, 0], "v": pv[:, 1], "stamp": stamp_ns * 1e-9,
                          "t_ns": t_ns, "stamp_ns": stamp_ns}
        elif kind in ("cmd", "cmd_stamped"):
            t_ns = np.array([r[0] for r in rows[topic]], dtype=np.int64)
            u = np.array([r[1] for r in rows[topic]], dtype=float)
            out[topic] = {"t": t_ns * 1e-9, "u": u, "t_ns": t_ns}
        else:
            out[topic] = {"t": np.array([t for t, _ in rows[topic]], dtype=float),
                          "values": [d for _, d in rows[topic]]}
    return out


@dataclass(frozen=True)
class Topic:
    """A topic chosen for a role, and why (printed, so a user sees which data were used)."""

    name: str
    reason: str
    kind: str = ""  #: how :func:`read_topics` reads it: odom, cmd, cmd_stamped or diag


def _match_fraction(diag_values, value_key, stamp_key, odom) -> float:
    """Share of the diagnostics whose ``(stamp, value)`` is a message of ``odom`` (the node's record of its input)."""
    pairs = set(zip(np.round(odom["stamp"], 9).tolist(), odom["p"].tolist()))
    hits = total = 0
    for d in diag_values:
        p, stamp = _float(d.get(value_key)), _float(d.get(stamp_key))
        if not (math.isfinite(p) and math.isfinite(stamp)) or stamp <= 0.0:
            continue
        total += 1
        hits += (round(stamp, 9), p) in pairs
    return hits / total if total else 0.0


def select_topics(path, *, ego=None, front=None, cmd=None, diagnostics=None, need=()) -> dict:
    """Which topic of the bag plays each role (``ego``, ``front``, ``cmd``, ``diagnostics``).

    A topic given by name must exist with the role's type. Otherwise, in this order: the
    ``safety_filter`` node's own diagnostics (the DiagnosticArray topic holding its status;
    the odometry topics whose ``(header stamp, x)`` match the ``ego_stamp, p`` /
    ``front_stamp, p_f`` it reported; the Twist or TwistStamped topic carrying its ``u``), the node's default
    name, the only topic of the type. Returns ``{role: Topic}`` for the roles found; a role
    in ``need`` that is not found raises ``ValueError`` listing the candidates.
    """

    types = bag_topics(path)
    # the message types a role accepts, and how each is read (the node records Twist or TwistStamped)
    accepted = {"odom": (TYPES["odom"],), "cmd": (TYPES["cmd"], TYPES["cmd_stamped"]), "diag": (TYPES["diag"],)}
    read_as = {TYPES["odom"]: "odom", TYPES["cmd"]: "cmd", TYPES["cmd_stamped"]: "cmd_stamped", TYPES["diag"]: "diag"}
    roles = {"ego": ("odom", ego, "ego_odom_topic", "--ego-topic"),
             "front": ("odom", front, "front_odom_topic", "--front-topic"),
             "cmd": ("cmd", cmd, "cmd_vel_topic", "--cmd-topic"),
             "diagnostics": ("diag", diagnostics, "diagnostics_topic", "--diagnostics-topic")}
    chosen = {}
    for role, (kind, name, _, option) in roles.items():
        if name is not None:
            if name not in types:
                raise ValueError(f"{role} topic {name!r} ({option}) is not in the bag; it has {sorted(types)}")
            if types[name] not in accepted[kind]:
                raise ValueError(f"{role} topic {name!r} is a {types[name]}, not a {' or a '.join(accepted[kind])}")
            chosen[role] = Topic(name, "given")
    candidates = {kind: sorted(t for t, ty in types.items() if ty in accepted[kind]) for kind in accepted}
    kinds = {t: read_as[types[t]] for ts in candidates.values() for t in ts}
    data = read_topics(path, kinds) if kinds else {}

    if "diagnostics" not in chosen:
        with_status = [t for t in candidates["diag"] if data[t]["values"]]
        if with_status:
            best = max(with_status, key=lambda t: (t == DEFAULT_TOPICS["diagnostics_topic"], len(data[t]["values"])))
            chosen["diagnostics"] = Topic(best, "holds the safety_filter status")
    diag = data[chosen["diagnostics"].name]["values"] if "diagnostics" in chosen else []

    taken = {t.name for t in chosen.values()}
    for role, value_key, stamp_key in (("ego", "p", "ego_stamp"), ("front", "p_f", "front_stamp")):
        if role in chosen or not diag:
            continue
        scores = {t: _match_fraction(diag, value_key, stamp_key, data[t]) for t in candidates["odom"] if t not in taken}
        if scores and max(scores.values()) > 0.5:
            best = max(scores, key=scores.get)
            chosen[role] = Topic(best, f"matches the safety_filter's reported {value_key} on "
                                       f"{100 * scores[best]:.0f}% of its ticks")
            taken.add(best)
    if "cmd" not in chosen and diag:
        reported = {u for u in (_float(d.get("u")) for d in diag) if math.isfinite(u)}
        scores = {}
        for t in candidates["cmd"]:
            u = data[t]["u"]
            scores[t] = float(np.mean([x in reported for x in u.tolist()])) if u.size else 0.0
        if scores and max(scores.values()) > 0.5:
            best = max(scores, key=scores.get)
            chosen["cmd"] = Topic(best, f"carries the safety_filter's u ({100 * scores[best]:.0f}% of its messages)")
    for role, (kind, _, default_key, option) in roles.items():
        if role in chosen:
            continue
        if role == "diagnostics":  # only a topic holding the node's status is of use
            if role in need:
                raise ValueError(f"no diagnostics topic holds a safety_filter status (the bag's {TYPES['diag']} "
                                 f"topics are {candidates[kind]}); name one with {option}")
            continue
        default = DEFAULT_TOPICS[default_key]
        free = [t for t in candidates[kind] if t not in {c.name for c in chosen.values()}]
        if default in free:
            chosen[role] = Topic(default, "the node's default name")
        elif len(free) == 1 and role != "front" and not (role == "ego" and "front" in need):
            chosen[role] = Topic(free[0], f"the only {' or '.join(accepted[kind])} topic")
        elif role in need:
            raise ValueError(f"no {role} topic found: the bag's {' or '.join(accepted[kind])} topics are "
                             f"{candidates[kind]}; "
                             f"name one with {option}")
    for role, topic in chosen.items():
        chosen[role] = Topic(topic.name, topic.reason, read_as[types[topic.name]])
    return chosen


def read_bag(path, *, ego_topic=None, front_topic=None, cmd_topic=None, diagnostics_topic=None,
             need=()) -> dict:
    """The recorded run as arrays (times in seconds of the node clock).

    Keys: ``ego_t, ego_p, ego_v, ego_stamp``; ``front_t, front_p, front_v, front_stamp``;
    ``cmd_t, cmd_u``; ``diag_t, level, message, armed, s, u, u_nom, c, c_dot, slack, gap``;
    ``topics``: ``{role: Topic}`` as chosen by :func:`select_topics` (topics not given are
    taken from the bag); a role not found has empty arrays unless it is in ``need``.
    """
    topics = select_topics(path, ego=ego_topic, front=front_topic, cmd=cmd_topic, diagnostics=diagnostics_topic,
                           need=need)
    data = read_topics(path, {t.name: t.kind for t in topics.values()})
    empty_odom = {k: np.zeros(0) for k in ("t", "p", "v", "stamp")}
    out = {}
    for role in ("ego", "front"):
        src = data[topics[role].name] if role in topics else empty_odom
        for k in ("t", "p", "v", "stamp"):
            out[f"{role}_{k}"] = src[k]
    cmd = data[topics["cmd"].name] if "cmd" in topics else {"t": np.zeros(0), "u": np.zeros(0)}
    out["cmd_t"], out["cmd_u"] = cmd["t"], cmd["u"]
    diag = data[topics["diagnostics"].name] if "diagnostics" in topics else {"t": np.zeros(0), "values": []}
    values = diag["values"]
    out["diag_t"] = diag["t"]
    out["level"] = np.array([d.get("level", -1) for d in values], dtype=int)
    out["message"] = [d.get("message", "") for d in values]
    out["armed"] = np.array([d.get("armed") == "True" for d in values], dtype=bool)
    for key in ("s", "u", "u_nom", "c", "c_dot", "slack", "gap", "p", "v", "p_f", "v_f", "a_f", "ego_stamp", "front_stamp"):
        out[key] = np.array([_float(d.get(key)) for d in values], dtype=float)
    out["topics"] = topics
    return out


def read_planar_run(path, *, scan_topic=None, odom_topic=None, ground_truth_topic=None) -> dict:
    """The 2-D emulator's run from a bag ``obstacle-sim`` recorded: poses, commands and scans.

    Topics by type unless named: the one LaserScan topic; of the Odometry topics, the one named
    ``*ground_truth`` is the true pose and the other the odometry. Returns ``truth`` and
    ``odometry`` (``t`` and ``pose``: (n, 3) x, y, yaw, from the header stamps), ``commands``
    (``{topic: {"t", "u": (n, 2) v, omega}}``) and ``scans`` (a list of ``(stamp, angle_min,
    angle_increment, range_min, range_max, ranges)``). ``ValueError`` names what is missing.
    """
    from rosbags.rosbag2 import Reader

    types = bag_topics(path)
    by_type = lambda kind: sorted(topic for topic, msgtype in types.items() if msgtype == TYPES[kind])  # noqa: E731
    scans, odometry = by_type("scan"), by_type("odom")
    if scan_topic is None:
        if len(scans) != 1:
            raise ValueError(f"bag {str(path)!r} holds {len(scans)} LaserScan topics ({scans}); name one with --scan-topic")
        scan_topic = scans[0]
    if ground_truth_topic is None:
        named = [topic for topic in odometry if topic.rstrip("/").endswith("ground_truth")]
        ground_truth_topic = named[0] if named else None
    if odom_topic is None:
        others = [topic for topic in odometry if topic != ground_truth_topic]
        odom_topic = others[0] if others else None
    for role, topic in (("scan", scan_topic), ("odometry", odom_topic), ("ground truth", ground_truth_topic)):
        if topic is None or topic not in types:
            raise ValueError(f"bag {str(path)!r} has no {role} topic (topics: {sorted(types)})")
    command_topics = by_type("cmd")
    store = _typestore()
    poses = {odom_topic: [], ground_truth_topic: []}
    commands = {topic: [] for topic in command_topics}
    out_scans = []
    with Reader(Path(path)) as reader:
        wanted = {scan_topic, odom_topic, ground_truth_topic, *command_topics}
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, ts, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == scan_topic:
                out_scans.append((stamp_seconds(msg.header.stamp), msg.angle_min, msg.angle_increment, msg.range_min,
                                  msg.range_max, np.asarray(msg.ranges, dtype=float)))
            elif conn.topic in poses:
                poses[conn.topic].append((stamp_seconds(msg.header.stamp), msg.pose.pose.position.x,
                                          msg.pose.pose.position.y, yaw_of(msg.pose.pose.orientation)))
            else:
                commands[conn.topic].append((ts * 1e-9, msg.linear.x, msg.angular.z))

    def _poses(rows):
        rows = np.array(rows, dtype=float).reshape(-1, 4)
        return {"t": rows[:, 0], "pose": rows[:, 1:]}

    return {"truth": _poses(poses[ground_truth_topic]), "odometry": _poses(poses[odom_topic]),
            "commands": {topic: {"t": np.array([r[0] for r in rows], dtype=float),
                                 "u": np.array([r[1:] for r in rows], dtype=float).reshape(-1, 2)}
                         for topic, rows in commands.items()},
            "scans": out_scans,
            "topics": {"scan": scan_topic, "odometry": odom_topic, "ground_truth": ground_truth_topic}}
