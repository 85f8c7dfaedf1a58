"""Writing real rosbag2 bags (MCAP or sqlite3) with ``rosbags``, for tests that need a bag without ROS processes.

The messages are the Jazzy types of the ``rosbags`` typestore, CDR serialised,
exactly what ``ros2 bag record`` stores; the bags are read back through the
same ``rosbags`` reader the code uses, so a test sees real files.
"""

from __future__ import annotations

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
_T = STORE.types

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def _time(t_ns: int):
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return _T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _header(t_ns: int, frame="odom"):
    return _T["std_msgs/msg/Header"](stamp=_time(t_ns), frame_id=frame)


def _vec(x=0.0):
    return _T["geometry_msgs/msg/Vector3"](x=float(x), y=0.0, z=0.0)


def twist(u: float):
    return _T["geometry_msgs/msg/Twist"](linear=_vec(u), angular=_vec())


def twist_stamped(stamp_ns: int, u: float):
    return _T["geometry_msgs/msg/TwistStamped"](header=_header(stamp_ns, "base_link"), twist=twist(u))


def odometry(stamp_ns: int, p: float, v: float):
    pose = _T["geometry_msgs/msg/Pose"](
        position=_T["geometry_msgs/msg/Point"](x=float(p), y=0.0, z=0.0),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return _T["nav_msgs/msg/Odometry"](
        header=_header(stamp_ns),
        child_frame_id="base_link",
        pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=_T["geometry_msgs/msg/TwistWithCovariance"](twist=twist(v), covariance=np.zeros(36)),
    )


def diagnostics(stamp_ns: int, values: dict, name="safety_filter", level=0, message="ok"):
    kvs = [_T["diagnostic_msgs/msg/KeyValue"](key=k, value=repr(v) if isinstance(v, float) else str(v))
           for k, v in values.items()]
    status = _T["diagnostic_msgs/msg/DiagnosticStatus"](level=level, name=name, message=message, hardware_id="",
                                                        values=kvs)
    return _T["diagnostic_msgs/msg/DiagnosticArray"](header=_header(stamp_ns, ""), status=[status])


MSGTYPES = {"odom": "nav_msgs/msg/Odometry", "cmd": "geometry_msgs/msg/Twist",
            "cmd_stamped": "geometry_msgs/msg/TwistStamped",
            "diag": "diagnostic_msgs/msg/DiagnosticArray", "bool": "std_msgs/msg/Bool"}


def write_bag(path, messages, storage="mcap", version=9):
    """``messages``: iterable of ``(topic, kind, t_ns, msg)`` (``kind`` a key of :data:`MSGTYPES`), any order."""
    messages = sorted(messages, key=lambda m: m[2])
    with Writer(path, version=version, storage_plugin=STORAGES[storage]) as writer:
        conns = {}
        for topic, kind, t_ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, MSGTYPES[kind], typestore=STORE)
            writer.write(conns[topic], int(t_ns), STORE.serialize_cdr(msg, MSGTYPES[kind]))
    return path


def plant_run(tau, k, dt, n, *, v0=0.0, noise=0.0, seed=0, commands=None):
    """A run of the plant ``(tau, k)`` under zero-order hold: ``(t, v_true, v_measured, u)``.

    ``commands``: ``n`` commands (default: a seeded random staircase in [0, 0.4] changing
    every 5-20 ticks, which excites both the lag and the gain). Measured speeds carry
    uniform noise in ``[-noise, noise]``. ``u`` has ``n`` entries, the speeds ``n + 1``.
    """
    from safefilter.cruise.plant import zoh_step

    rng = np.random.default_rng(seed)
    if commands is None:
        commands = np.empty(n)
        i = 0
        while i < n:
            hold = int(rng.integers(5, 21))
            commands[i:i + hold] = rng.uniform(0.0, 0.4)
            i += hold
    u = np.asarray(commands, dtype=float)
    v = np.empty(n + 1)
    v[0] = v0
    p = 0.0
    for j in range(n):
        p, v[j + 1] = zoh_step(p, v[j], u[j], dt, tau, k)
    v_meas = v + rng.uniform(-noise, noise, size=v.shape) if noise > 0.0 else v.copy()
    t = np.arange(n + 1) * dt
    return t, v, v_meas, u
