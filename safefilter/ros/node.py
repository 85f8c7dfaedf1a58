"""``safety_filter``: the ROS 2 (Jazzy) node, thin glue around :class:`safefilter.ros.logic.SafetyLogic`.

Subscribes the ego and front odometry (or a LaserScan for the front), the arm topic and, when set,
a nominal command; each tick (on a ``1/dt`` timer, or on receipt of the ego odometry or of the
nominal) publishes the filtered ``cmd_vel`` first, then ``/diagnostics`` on a change or every
``diagnostics_period``. Parameters are declared from :func:`safefilter.ros.config.node_parameter_specs`;
a change is validated as a whole and rebuilds the filter. Service ``~/reset_model`` (adaptive mode).

Topics, QoS, arming, diagnostics, parameters and how to run it: docs/ros.md.
"""

from __future__ import annotations

import math
import struct
import sys

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import ClockChange, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from safefilter.names import DIAGNOSTIC_NAME
from safefilter.cruise.presets import PRESETS
from safefilter.ros.config import NodeConfig, node_parameter_specs
from safefilter.ros.logic import DiagnosticsThrottle, SafetyLogic
from safefilter.ros.runtime import ARM_QOS, ARM_QOS_VOLATILE, make_executor, run_node, spin

__all__ = [
    "SafetyFilterNode",
    "main",
    "ARM_QOS",
    "ARM_QOS_VOLATILE",
    "make_executor",
    "spin",
    "odom_fields",
    "parameter_descriptor",
]

_VECTOR_FIELDS = (("linear", "y"), ("linear", "z"), ("angular", "x"), ("angular", "y"), ("angular", "z"))


def parameter_descriptor(spec: dict) -> ParameterDescriptor:
    """The ROS parameter descriptor of a declared parameter (:func:`safefilter.parameters.parameter`):
    its description with unit and allowed values, ``read_only`` when start-up only. Typing is
    dynamic (``-p u_min:=0``, an int, is fine); every value is validated by :class:`NodeConfig`."""
    text = spec["description"]
    if spec["unit"]:
        text += f" [{spec['unit']}]"
    if spec["choices"]:
        text += f" (one of {', '.join(spec['choices'])})"
    return ParameterDescriptor(description=text, read_only=spec["startup_only"], dynamic_typing=True)


_LEVEL_BYTES = {level: bytes([level]) for level in (0, 1, 2, 3)}

_U32 = {0: struct.Struct(">I"), 1: struct.Struct("<I")}
_STAMP = {0: struct.Struct(">iI"), 1: struct.Struct("<iI")}
_D = {0: struct.Struct(">d"), 1: struct.Struct("<d")}


def odom_fields(data: bytes):
    """``(p, v, stamp_ns)`` = ``pose.pose.position.x``, ``twist.twist.linear.x`` and the header stamp
    read straight from a CDR-serialised ``nav_msgs/Odometry`` (what a raw subscription delivers).

    Deserialising the whole message in rclpy costs ~40 us (two 36-double covariances become Python
    objects); this reads the three fields in ~1 us. Layout (plain CDR, XCDR1, as rmw_fastrtps
    writes ROS 2 messages; alignment counted after the 4-byte encapsulation header): stamp
    ``int32 sec, uint32 nanosec``; ``frame_id``, ``child_frame_id`` (``uint32`` length incl. the
    NUL, then the bytes); 8-aligned ``pose.pose`` (position, orientation: 7 doubles), its
    covariance (36 doubles), then ``twist.twist.linear.x``. Returns ``None`` for another
    encapsulation (the caller then deserialises the message).
    """
    if len(data) < 4 or data[0] != 0 or data[1] > 1:
        return None  # not CDR_BE (0x0000) / CDR_LE (0x0001)
    le = data[1]
    u32 = _U32[le]
    sec, nsec = _STAMP[le].unpack_from(data, 4)
    off = 8  # relative to the body (data[4:])
    for _ in range(2):  # frame_id, child_frame_id
        off = (off + 3) & ~3
        off += 4 + u32.unpack_from(data, 4 + off)[0]
    off = (off + 7) & ~7
    d = _D[le]
    p = d.unpack_from(data, 4 + off)[0]
    v = d.unpack_from(data, 4 + off + 344)[0]  # 7 + 36 doubles further
    return p, v, sec * 1_000_000_000 + nsec


def _fmt(value) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _odom_fields_slow(data: bytes):
    msg = deserialize_message(data, Odometry)
    stamp = msg.header.stamp
    return msg.pose.pose.position.x, msg.twist.twist.linear.x, stamp.sec * 1_000_000_000 + stamp.nanosec


class SafetyFilterNode(Node):
    def __init__(self, **kwargs):
        super().__init__("safety_filter", **kwargs)
        specs = node_parameter_specs()
        # the preset, then the mode, set the other parameters' defaults: a value given explicitly wins
        self.declare_parameter("preset", specs["preset"]["default"], parameter_descriptor(specs["preset"]))
        preset = self.get_parameter("preset").value
        defaults = NodeConfig.parameter_defaults(preset if preset in PRESETS else "")
        self.declare_parameter("mode", defaults["mode"], parameter_descriptor(specs["mode"]))
        defaults = NodeConfig.parameter_defaults(preset if preset in PRESETS else "", self.get_parameter("mode").value)
        for name, spec in specs.items():
            if name not in ("preset", "mode"):
                self.declare_parameter(name, defaults[name], parameter_descriptor(spec))
        values = {name: self.get_parameter(name).value for name in specs}
        self._parameter_names = frozenset(specs)
        self.config = NodeConfig.from_values(values)  # bad start-up values: ValueError naming the field
        self.logic = SafetyLogic(self.config)
        self.logic.warm_up()  # compile the kernels before the first tick

        self.recorder = None
        if self.config.record_path:
            from safefilter.ros.bag import BagRecorder

            self.recorder = BagRecorder.for_node(
                self.config.record_path,
                ego_topic=self.config.ego_odom_topic,
                front_topic=self.config.front_odom_topic,
                cmd_topic=self.config.cmd_vel_topic,
                diagnostics_topic=self.config.diagnostics_topic,
                cmd_stamped=self.config.enable_stamped_cmd_vel,
            )

        cfg = self.config
        self._clock_handle = self.get_clock().handle
        self._on_ego_tick = cfg.publish_on == "ego"
        self._on_nominal_tick = cfg.publish_on == "nominal"
        self._stamped = cfg.enable_stamped_cmd_vel
        cmd_type = TwistStamped if self._stamped else Twist
        self._cmd = cmd_type()  # reused: publish() serialises synchronously
        self._twist = self._cmd.twist if self._stamped else self._cmd
        self._diag_throttle = DiagnosticsThrottle(cfg.diagnostics_period)
        self._diag_arr = DiagnosticArray()
        self._diag_status = DiagnosticStatus(name=DIAGNOSTIC_NAME, hardware_id=self.get_name())
        self._diag_arr.status = [self._diag_status]
        self._diag_kvs: dict = {}
        self.cmd_pub = self.create_publisher(cmd_type, cfg.cmd_vel_topic, 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, cfg.diagnostics_topic, 10)
        # raw: the CDR bytes, of which odom_fields reads the three fields used (no full deserialisation)
        self.create_subscription(Odometry, cfg.ego_odom_topic, self._on_ego, 10, raw=True)
        if cfg.front_source == "odometry":
            self.create_subscription(Odometry, cfg.front_odom_topic, self._on_front, 10, raw=True)
        else:
            self.create_subscription(LaserScan, cfg.scan_topic, self._on_scan, 10)
        if cfg.nominal_cmd_topic:
            self.create_subscription(cmd_type, cfg.nominal_cmd_topic, self._on_nominal, 10)
        self.create_subscription(Bool, cfg.arm_topic, self._on_arm, ARM_QOS if cfg.arm_transient_local else ARM_QOS_VOLATILE)
        # a simulator restart or a looping bag sets the clock back: drop the inputs and disarm
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=self._on_clock_jump,
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # adaptive mode: forget what was learned (after a falsification, or a change of robot)
        self.create_service(Trigger, "~/reset_model", self._on_reset_model)
        self.timer = self.create_timer(cfg.params.dt, self._on_tick)
        self.get_logger().info(
            f"safety_filter up: mode={cfg.mode} backend={cfg.backend} dt={cfg.params.dt} "
            f"publish_on={cfg.publish_on} diagnostics_period={cfg.diagnostics_period} executor={cfg.executor} "
            f"ego={cfg.ego_odom_topic} front={cfg.front_odom_topic if cfg.front_source == 'odometry' else cfg.scan_topic} "
            f"nominal={cfg.nominal_cmd_topic or '(built-in law)'} cmd={cfg.cmd_vel_topic} arm={cfg.arm_topic}"
            f"{' (transient local)' if cfg.arm_transient_local else ''}"
        )

    # ----------------------------------------------------------------- callbacks
    def _now_ns(self) -> int:
        h = self._clock_handle  # Clock.now() without building a Time object
        with h:
            return h.get_now().nanoseconds

    def _on_ego(self, data: bytes):
        now = self._now_ns()
        f = odom_fields(data) or _odom_fields_slow(data)
        self.logic.on_ego(f[0], f[1], f[2], now)
        if self._on_ego_tick:
            self._tick(now)  # publish_on = "ego": the command first, the record after
        if self.recorder:
            self.recorder.write_raw(self.config.ego_odom_topic, data, now)

    def _on_front(self, data: bytes):
        now = self._now_ns()
        f = odom_fields(data) or _odom_fields_slow(data)
        self.logic.on_front(f[0], f[1], f[2], now)
        if self.recorder:
            self.recorder.write_raw(self.config.front_odom_topic, data, now)

    def _on_scan(self, msg: LaserScan):
        now = self._now_ns()
        stamp = msg.header.stamp
        ranges = np.frombuffer(msg.ranges, dtype=np.float32) if len(msg.ranges) else np.zeros(0)
        scan = (msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max, ranges)
        self.logic.on_scan(scan, stamp.sec * 1_000_000_000 + stamp.nanosec, now)

    def _on_nominal(self, msg):
        now = self._now_ns()
        twist = msg.twist if self._stamped else msg
        finite = all(math.isfinite(getattr(getattr(twist, a), b)) for a, b in _VECTOR_FIELDS)
        if self._stamped:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        else:
            stamp = now
        self.logic.on_nominal(twist.linear.x, msg, stamp, now, finite)
        if self._on_nominal_tick:
            self._tick(now)

    def _on_clock_jump(self, jump):
        back = jump.delta.nanoseconds < 0
        changed = jump.clock_change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED)
        if not (back or changed):
            return
        had_state = self.logic.armed or self.logic.ego.received_ns is not None
        self.logic.on_clock_jump()
        if had_state:
            what = f"jumped back by {-jump.delta.nanoseconds * 1e-9:.3f} s" if back else "changed its time source"
            self.get_logger().warning(f"the clock {what}: inputs dropped, disarmed (arm again once inputs are fresh)")

    def _on_arm(self, msg: Bool):
        self.logic.request_arm(bool(msg.data))
        self.get_logger().info("arm requested" if msg.data else "disarmed")

    def _on_tick(self):
        """The ``1/dt`` timer: a control tick (``publish_on = "timer"``) or the ego watchdog (``"ego"``)."""
        now = self._now_ns()
        if self._on_ego_tick and not self.logic.ego_timed_out(now):
            return  # ego odometry flows: its callbacks publish
        if self._on_nominal_tick and not self.logic.nominal_timed_out(now):
            return  # nominal commands flow: their callbacks publish
        self._tick(now)

    def _tick(self, now: int):
        out = self.logic.tick(now)
        if out.publish:
            cmd = self._fill_command(out, now)
            self.cmd_pub.publish(cmd)  # the command first: the diagnostics do not delay it
            if self.recorder:
                self.recorder.write(self.config.cmd_vel_topic, cmd, now)
        if self._diag_throttle.due(now, out.level, out.message):
            arr = self._diagnostics(out, now)
            self.diag_pub.publish(arr)
            if self.recorder:
                self.recorder.write(self.config.diagnostics_topic, arr, now)

    def _fill_command(self, out, now: int):
        """The reused output message: ``linear.x = u``; the other fields (and, stamped, the header)
        from the nominal it was made from, else zero (and the node clock, ``base_frame_id``)."""
        cmd, twist = self._cmd, self._twist
        nominal = out.nominal
        src = None if nominal is None else (nominal.twist if self._stamped else nominal)
        for a, b in _VECTOR_FIELDS:
            setattr(getattr(twist, a), b, 0.0 if src is None else getattr(getattr(src, a), b))
        twist.linear.x = out.u  # finite float (SafetyLogic.tick)
        if self._stamped:
            if nominal is not None:
                stamp = nominal.header.stamp  # copied field by field: cmd's stamp object is reused
                cmd.header.stamp.sec, cmd.header.stamp.nanosec = stamp.sec, stamp.nanosec
                cmd.header.frame_id = nominal.header.frame_id
            else:
                cmd.header.stamp.sec, cmd.header.stamp.nanosec = divmod(now, 1_000_000_000)
                cmd.header.frame_id = self.config.base_frame_id
        return cmd

    def _diagnostics(self, out, now: int) -> DiagnosticArray:
        """Fill the reused DiagnosticArray (and its reused KeyValues) from a tick's output."""
        arr, st, kvs = self._diag_arr, self._diag_status, self._diag_kvs
        arr.header.stamp.sec, arr.header.stamp.nanosec = divmod(now, 1_000_000_000)
        st.level = _LEVEL_BYTES.get(out.level) or bytes([out.level])
        st.message = out.message
        values = []
        for key, value in out.values.items():
            kv = kvs.get(key)
            if kv is None:
                kv = kvs[key] = KeyValue(key=key)
            kv.value = repr(value) if value.__class__ is float else str(value)
            values.append(kv)
        st.values = values
        return arr

    def _on_reset_model(self, request, response):
        response.message = self.logic.reset_model()
        response.success = self.config.mode == "adaptive"
        self.get_logger().info(response.message)
        return response

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in self._parameter_names}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            new = self.config.with_changes(changes)
            self.logic.configure(new)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:  # noqa: BLE001 - e.g. a backend that fails to build: keep the old filter
            return SetParametersResult(successful=False, reason=f"{type(exc).__name__}: {exc}")
        old_dt = self.config.params.dt
        self.config = new
        if new.diagnostics_period != self._diag_throttle.period_ns * 1e-9:
            self._diag_throttle = DiagnosticsThrottle(new.diagnostics_period)
        if new.params.dt != old_dt:
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(new.params.dt, self._on_tick)
        self.get_logger().info(f"parameters changed: {changes}")
        return SetParametersResult(successful=True)

    def close(self):
        if self.recorder:
            self.recorder.close()
            self.recorder = None


def main(argv=None) -> int:
    """Entry point: ``argv`` (default ``sys.argv[1:]``) may hold ``--ros-args ...``."""
    return run_node(SafetyFilterNode, list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
