"""Recording the ``safety_filter`` node's inputs and outputs to rosbag2 (MCAP), reading them back, plotting.

:class:`BagRecorder` (used by the node when ``record_path`` is set) writes the
ego and front odometry (``nav_msgs/msg/Odometry``), the commands
(``geometry_msgs/msg/Twist``) and the diagnostics
(``diagnostic_msgs/msg/DiagnosticArray``) as received/published, CDR
serialised by rclpy, each stamped with the node clock (sim time under
``use_sim_time``) into a rosbag2 bag (format version 9, MCAP storage) written
with ``rosbags`` (``ros2 bag`` is not needed). The message definitions come
from the ``rosbags`` typestore for ROS 2 Jazzy, so ``ros2 bag info/play`` and
Foxglove read the bag.

:func:`read_bag` returns the run as numpy arrays; ``safefilter plot BAG --out
DIR`` (:func:`plot_main`) draws the paper's figures from it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

__all__ = ["BagRecorder", "read_bag", "plot_bag", "plot_main", "TYPES"]

TYPES = {
    "odom": "nav_msgs/msg/Odometry",
    "cmd": "geometry_msgs/msg/Twist",
    "cmd_stamped": "geometry_msgs/msg/TwistStamped",
    "diag": "diagnostic_msgs/msg/DiagnosticArray",
}


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class BagRecorder:
    """An open rosbag2 MCAP bag at ``path`` (which must not exist yet) with the node's four topics."""

    def __init__(self, path, *, ego_topic, front_topic, cmd_topic, diagnostics_topic="/diagnostics", cmd_stamped=False):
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
        for topic, kind in ((ego_topic, "odom"), (front_topic, "odom"), (cmd_topic, "cmd_stamped" if cmd_stamped else "cmd"), (diagnostics_topic, "diag")):
            if topic not in self._conns:
                self._conns[topic] = self._writer.add_connection(topic, TYPES[kind], typestore=store)
        self.path = path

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
        if st.name != "safety_filter":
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


def read_bag(path, *, ego_topic=None, front_topic=None, cmd_topic=None, diagnostics_topic="/diagnostics") -> dict:
    """The recorded run as arrays (times in seconds of the node clock).

    Keys: ``ego_t, ego_p, ego_v, ego_stamp``; ``front_t, front_p, front_v, front_stamp``;
    ``cmd_t, cmd_u``; ``diag_t, level, message, armed, s, u, u_nom, c, c_dot, slack, gap``.
    Topics default to the node's defaults; odometry topics are told apart by name.
    """
    from rosbags.rosbag2 import Reader

    from safefilter.names import DEFAULT_TOPICS

    ego_topic = ego_topic or DEFAULT_TOPICS["ego_odom_topic"]
    front_topic = front_topic or DEFAULT_TOPICS["front_odom_topic"]
    cmd_topic = cmd_topic or DEFAULT_TOPICS["cmd_vel_topic"]
    store = _typestore()
    rows = {k: [] for k in ("ego", "front", "cmd", "diag")}
    with Reader(Path(path)) as reader:
        for conn, ts, raw in reader.messages():
            if conn.topic not in (ego_topic, front_topic, cmd_topic, diagnostics_topic):
                continue
            msg = store.deserialize_cdr(raw, conn.msgtype)
            t = ts * 1e-9
            if conn.topic in (ego_topic, front_topic):
                stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                key = "ego" if conn.topic == ego_topic else "front"
                rows[key].append((t, msg.pose.pose.position.x, msg.twist.twist.linear.x, stamp))
            elif conn.topic == cmd_topic:
                rows["cmd"].append((t, (msg.twist if hasattr(msg, "twist") else msg).linear.x))
            else:
                d = _diag_values(msg)
                if d:
                    rows["diag"].append((t, d))
    out = {}
    for key in ("ego", "front"):
        arr = np.array(rows[key], dtype=float).reshape(-1, 4)
        out[f"{key}_t"], out[f"{key}_p"], out[f"{key}_v"], out[f"{key}_stamp"] = arr.T
    arr = np.array(rows["cmd"], dtype=float).reshape(-1, 2)
    out["cmd_t"], out["cmd_u"] = arr.T
    out["diag_t"] = np.array([t for t, _ in rows["diag"]], dtype=float)
    out["level"] = np.array([d.get("level", -1) for _, d in rows["diag"]], dtype=int)
    out["message"] = [d.get("message", "") for _, d in rows["diag"]]
    out["armed"] = np.array([d.get("armed") == "True" for _, d in rows["diag"]], dtype=bool)
    for key in ("s", "u", "u_nom", "c", "c_dot", "slack", "gap", "p", "v", "p_f", "v_f", "a_f", "ego_stamp", "front_stamp"):
        out[key] = np.array([_float(d.get(key)) for _, d in rows["diag"]], dtype=float)
    return out


def plot_bag(path, out_dir) -> list[Path]:
    """Draw ``control_inputs.png`` and ``positions.png`` (the paper's Fig. 1a/2 layout) from a bag.

    Time axis: ``s`` (time since arming) over the armed ticks; the commands
    and positions are the ones the node published and received.
    """
    from safefilter.figures import inputs_figure, positions_figure

    run = read_bag(path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    armed = run["armed"]
    if not armed.any():
        raise ValueError(f"bag {str(path)!r} holds no armed tick (nothing to plot)")
    s = run["s"][armed]
    inputs = inputs_figure(s, (("u (published)", run["u"][armed]), ("u_nom", run["u_nom"][armed])),
                           out_dir / "control_inputs.png", title="Control inputs (recorded; t since arming)")
    positions = positions_figure(s, (("p (ego)", run["p"][armed]),), out_dir / "positions.png",
                                 p_front=run["p_f"][armed], title="Positions (recorded; t since arming)")
    return [Path(inputs), Path(positions)]


def plot_main(argv=None) -> int:
    """``safefilter plot BAG --out DIR``."""
    ap = argparse.ArgumentParser(prog="safefilter plot", description="Draw the paper's figures from a recorded bag.")
    ap.add_argument("bag", help="rosbag2 directory written by the node (record_path)")
    ap.add_argument("--out", default="out", help="output directory (default: out)")
    args = ap.parse_args(argv)
    try:
        paths = plot_bag(args.bag, args.out)
    except (ValueError, FileNotFoundError) as exc:
        print(f"safefilter plot: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # rosbags reader errors (not a bag, corrupt)
        print(f"safefilter plot: cannot read {args.bag!r}: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0
