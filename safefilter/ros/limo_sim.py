"""``limo-sim``: a ROS 2 emulator of the two LIMOs for closed-loop runs of ``safety_filter`` without hardware.

It owns the simulated time (``/clock``), publishes the ego odometry of a first-order-lag plant
integrated exactly under zero-order hold and the front car's odometry (and the ego's LaserScan),
arms the node at scenario start and applies the node's ``cmd_vel``. With ``lockstep:=true`` each tick
waits for the node's command, so the two-process loop reproduces ``simulate`` tick by tick. Fault
injection, measurement noise and a ``.npz`` log of the run are parameters.

The real robot (``cmd_delay``, ``tau2``, ``odom_latency``, ``odom_rate``) runs the plant on
:class:`safefilter.cruise.true_plant.TruePlant` (docs/realism.md).

The time line, the order of a tick that makes lock step exact, and every parameter: docs/ros.md
("limo-sim", "Implementation notes").
"""

from __future__ import annotations

import math
import sys
import time
from array import array

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool

from safefilter.names import DEFAULT_TOPICS
from safefilter.cruise.params import PAPER, FrontCar
from safefilter.ros.runtime import ARM_QOS, run_node
from safefilter.cruise.plant import front_state, zoh_step
from safefilter.cruise.true_plant import TruePlant

__all__ = ["LimoSim", "main"]


DEFAULTS = {
    "dt": PAPER.params.dt,
    "tau_hat": PAPER.tau_hat,
    "k_hat": PAPER.k_hat,
    "p0": PAPER.p0,
    "v0": PAPER.v0,
    "front_profile": PAPER.front.profile,
    "front_p0": PAPER.front.p0,
    "front_v0": PAPER.front.v0,
    "front_t_brake": PAPER.front.t_brake,
    "front_decel": PAPER.front.decel,
    "front_stop_duration": PAPER.front.stop_duration,
    "start_time": 1.0,
    "duration": 0.0,
    "lockstep": False,
    "lockstep_timeout": 0.5,
    # wall s between a tick's measurements and its /clock: DDS does not order two topics, and on a
    # loaded machine the tick at t_i was seen to run on the odometry of t_(i-1) without it
    # (docs/ros.md, `safefilter.ros.limo_sim`); as obstacle_sim's
    "settle": 0.01,
    "clock_first": False,
    "real_time_factor": 1.0,
    "arm": True,
    "wait_for_node": True,
    "wait_timeout": 60.0,
    "ego_odom_topic": DEFAULT_TOPICS["ego_odom_topic"],
    "front_odom_topic": DEFAULT_TOPICS["front_odom_topic"],
    "cmd_vel_topic": DEFAULT_TOPICS["cmd_vel_topic"],
    "arm_topic": DEFAULT_TOPICS["arm_topic"],
    "front_drop_start": -1.0,
    "front_drop_end": -1.0,
    "front_nan_start": -1.0,
    "front_nan_end": -1.0,
    "log_path": "",
    "publish_scan": True,
    "scan_topic": "/limo_1/scan",
    "scan_beams": 360,
    "scan_range_min": 0.1,
    "scan_range_max": 12.0,
    "scan_noise": 0.0,
    "scan_seed": 0,
    "front_length": 0.322,
    "front_width": 0.22,
    "odom_noise_v": 0.0,
    "odom_noise_p": 0.0,
    "seed": -1,
    "cmd_delay": 0.0,
    "tau2": 0.0,
    "odom_latency": 0.0,
    "odom_rate": 0.0,
}


def _in(t, start, end) -> bool:
    return start >= 0.0 and start <= t < end


class BoxScan:
    """Ranges of ``n`` beams over ``[-pi, pi)`` from the origin of the ego to an axis-aligned box.

    The box spans ``[p_f - length/2, p_f + length/2] x [-width/2, width/2]`` in a
    frame whose origin is the sensor (slab method, per beam: the nearest entry
    point with positive distance); a miss, or a return beyond ``range_max``, is
    ``+inf``; returns are clipped below at ``range_min`` (the sensor's floor).
    """

    def __init__(self, n: int, length: float, width: float, range_min: float, range_max: float, noise: float, seed: int):
        self.n = int(n)
        self.angle_min = -math.pi
        self.angle_increment = 2.0 * math.pi / self.n
        angles = self.angle_min + self.angle_increment * np.arange(self.n)
        self._cos, self._sin = np.cos(angles), np.sin(angles)
        self.length, self.width = float(length), float(width)
        self.range_min, self.range_max = float(range_min), float(range_max)
        self.noise = float(noise)
        self._rng = np.random.default_rng(int(seed))

    def ranges(self, gap: float) -> np.ndarray:
        """The ranges for a box centred ``gap`` m ahead of the sensor."""
        with np.errstate(divide="ignore", invalid="ignore"):
            x1 = (gap - 0.5 * self.length) / self._cos
            x2 = (gap + 0.5 * self.length) / self._cos
            y1 = (-0.5 * self.width) / self._sin
            y2 = (0.5 * self.width) / self._sin
            t_in = np.maximum(np.minimum(x1, x2), np.minimum(y1, y2))
            t_out = np.minimum(np.maximum(x1, x2), np.maximum(y1, y2))
        hit = (t_out >= t_in) & (t_in > 0.0)
        r = np.where(hit, t_in, np.inf)
        if self.noise > 0.0:
            r = r + self.noise * self._rng.standard_normal(self.n)
            r = np.where(np.isfinite(r), np.maximum(r, self.range_min), r)
        r[r > self.range_max] = np.inf
        return r


class LimoSim(Node):
    def __init__(self, **kwargs):
        super().__init__("limo_sim", **kwargs)
        dynamic = ParameterDescriptor(dynamic_typing=True)  # `-p duration:=5` (an int) is fine
        for name, value in DEFAULTS.items():
            self.declare_parameter(name, value, dynamic)
        g = {}
        for name, default in DEFAULTS.items():
            value = self.get_parameter(name).value
            try:
                g[name] = type(default)(value) if not isinstance(default, bool) else bool(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a {type(default).__name__}, got {value!r}") from None
        self.cfg = g
        for name in ("dt", "tau_hat", "k_hat"):
            if not (isinstance(g[name], float) and math.isfinite(g[name]) and g[name] > 0.0):
                raise ValueError(f"{name} must be a positive number, got {g[name]!r}")
        for name in ("odom_noise_v", "odom_noise_p", "cmd_delay", "tau2", "odom_latency", "odom_rate"):
            if not (math.isfinite(g[name]) and g[name] >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {g[name]!r}")
        self.rng = np.random.default_rng(None if g["seed"] < 0 else g["seed"])
        self.front = FrontCar(
            profile=g["front_profile"],
            p0=g["front_p0"],
            v0=g["front_v0"],
            t_brake=g["front_t_brake"],
            decel=g["front_decel"],
            stop_duration=g["front_stop_duration"],
        )
        self.dt = g["dt"]
        self.dt_ns = int(round(self.dt * 1e9))
        self.i0 = int(round(g["start_time"] / self.dt))
        self.n = int(round(g["duration"] / self.dt)) if g["duration"] > 0.0 else None
        self.p, self.v = float(g["p0"]), float(g["v0"])
        # the real robot (a delay, a second pole, stale odometry at its own rate): the true plant
        self.plant = None
        if any(g[name] > 0.0 for name in ("cmd_delay", "tau2", "odom_latency", "odom_rate")):
            self.plant = TruePlant(g["tau_hat"], g["k_hat"], g["tau2"], g["cmd_delay"], self.p, self.v)
            self._odom_queue = []  # (stamp, p, v) taken, not yet published
            self._next_stamp_index = -int(math.ceil(g["odom_latency"] * g["odom_rate"])) - 1 if g["odom_rate"] > 0.0 else 0

        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.ego_pub = self.create_publisher(Odometry, g["ego_odom_topic"], 10)
        self.front_pub = self.create_publisher(Odometry, g["front_odom_topic"], 10)
        self.arm_pub = self.create_publisher(Bool, g["arm_topic"], ARM_QOS)
        self.create_subscription(Twist, g["cmd_vel_topic"], self._on_cmd, 10)
        self.u = 0.0
        self.n_cmd = 0
        self.bad_cmds = 0
        self.u_nonfinite = False  # the command held now replaced a non-finite one
        self.meas = (self.p, self.v)  # the ego odometry last published
        # only when it is written: an unbounded in-memory log grew the process by ~200 bytes a tick
        self.log = ({k: array("d") for k in ("t", "p", "v", "p_f", "v_f", "u", "missed", "p_meas", "v_meas", "nonfinite")}
                    if g["log_path"] else None)
        self.scan_pub = None
        if g["publish_scan"]:
            if g["scan_beams"] < 1:
                raise ValueError(f"scan_beams must be >= 1, got {g['scan_beams']!r}")
            for name in ("front_length", "front_width", "scan_range_max"):
                if not (math.isfinite(g[name]) and g[name] > 0.0):
                    raise ValueError(f"{name} must be a positive number, got {g[name]!r}")
            if not (math.isfinite(g["scan_noise"]) and g["scan_noise"] >= 0.0):
                raise ValueError(f"scan_noise must be >= 0, got {g['scan_noise']!r}")
            self.box_scan = BoxScan(
                g["scan_beams"], g["front_length"], g["front_width"], g["scan_range_min"], g["scan_range_max"],
                g["scan_noise"], g["scan_seed"],
            )
            self.scan_pub = self.create_publisher(LaserScan, g["scan_topic"], 10)
            m = self._scan_msg = LaserScan()
            m.header.frame_id = "limo_1/laser"
            m.angle_min = self.box_scan.angle_min
            m.angle_increment = self.box_scan.angle_increment
            m.angle_max = self.box_scan.angle_min + self.box_scan.angle_increment * (self.box_scan.n - 1)
            m.scan_time = self.dt
            m.range_min, m.range_max = self.box_scan.range_min, self.box_scan.range_max

    def _on_cmd(self, msg: Twist):
        u = float(msg.linear.x)
        self.u_nonfinite = not math.isfinite(u)
        if self.u_nonfinite:
            self.bad_cmds += 1
            self.get_logger().warning(f"non-finite command {u!r} on {self.cfg['cmd_vel_topic']}: applying 0.0 "
                                      f"({self.bad_cmds} so far)", throttle_duration_sec=1.0)
            u = 0.0
        self.u = u
        self.n_cmd += 1

    def _measure(self, p=None, v=None):
        """The published ego odometry: the state (default: now) plus bounded uniform noise (none when both bounds are 0)."""
        g = self.cfg
        if p is None:
            p, v = self.p, self.v
        if g["odom_noise_p"] > 0.0 or g["odom_noise_v"] > 0.0:
            e_p, e_v = self.rng.uniform(-1.0, 1.0, size=2)
            p, v = p + g["odom_noise_p"] * e_p, v + g["odom_noise_v"] * e_v
        self.meas = (p, v)
        return p, v

    # ------------------------------------------------------------------
    def _odom(self, stamp_ns, frame, p, v) -> Odometry:
        m = Odometry()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        m.header.frame_id = "odom"
        m.child_frame_id = frame
        m.pose.pose.position.x = float(p)
        m.pose.pose.orientation.w = 1.0
        m.twist.twist.linear.x = float(v)
        return m

    def _publish_scan(self, stamp_ns, gap):
        m = self._scan_msg
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        m.ranges = array("f", self.box_scan.ranges(gap).astype(np.float32).tobytes())
        self.scan_pub.publish(m)

    def _send_clock(self, stamp_ns):
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(stamp_ns, 1_000_000_000)
        self.clock_pub.publish(c)

    def _wait_for_node(self, executor):
        g = self.cfg
        deadline = time.monotonic() + g["wait_timeout"]
        while time.monotonic() < deadline:
            if (
                self.count_publishers(g["cmd_vel_topic"]) > 0
                and self.ego_pub.get_subscription_count() > 0
                # the front as the node reads it: its odometry, or the lidar (front_source: scan; also
                # when this run publishes no scan, the node's subscription is there)
                and (self.front_pub.get_subscription_count() > 0 or self.count_subscribers(g["scan_topic"]) > 0)
                and self.clock_pub.get_subscription_count() > 0
                # the arm is sent once: a volatile subscription must be matched before it
                and (not g["arm"] or self.arm_pub.get_subscription_count() > 0)
            ):
                break
            self._send_clock(0)
            executor.spin_once(timeout_sec=0.05)
        else:
            self.get_logger().warning("no safety_filter node found; running anyway")
        end = time.monotonic() + 0.3  # let the node finish starting (timer creation after discovery)
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)

    def run(self, executor) -> int:
        g = self.cfg
        if g["wait_for_node"]:
            self._wait_for_node(executor)
        rtf = g["real_time_factor"]
        wall_next = time.monotonic()
        i = 0
        missed_total = 0
        while rclpy.ok():
            j = i - self.i0  # scenario tick
            if self.n is not None and j > self.n:
                break
            t_ns = i * self.dt_ns
            t = j * self.dt if j >= 0 else 0.0
            p_f, v_f, _ = front_state(self.front, t)
            if g["clock_first"]:
                self._send_clock(t_ns)
            if self.plant is None or j < 0:
                self.ego_pub.publish(self._odom(t_ns, "limo_1/base_link", *self._measure()))
            else:
                self._publish_stale_odometry(t, t_ns)
            if not _in(t, g["front_drop_start"], g["front_drop_end"]) or j < 0:
                v_pub = math.nan if (j >= 0 and _in(t, g["front_nan_start"], g["front_nan_end"])) else v_f
                self.front_pub.publish(self._odom(t_ns, "limo_2/base_link", p_f, v_pub))
            if self.scan_pub is not None:
                self._publish_scan(t_ns, p_f - self.p)
            if j == 0 and g["arm"]:
                self.arm_pub.publish(Bool(data=True))
            if g["settle"] > 0.0:
                time.sleep(g["settle"])
            if self.n is not None and j == self.n:
                self._send_clock(t_ns)  # final state published; no command is applied after it
                self._log(t, p_f, v_f, math.nan, False)
                break
            n_before = self.n_cmd
            self._send_clock(t_ns)
            missed = False
            if g["lockstep"]:
                start = time.monotonic()
                resend = start + 0.05
                while self.n_cmd == n_before and rclpy.ok():
                    now = time.monotonic()
                    if now - start > g["lockstep_timeout"]:
                        missed = True
                        break
                    if now > resend:
                        self._send_clock(t_ns)
                        resend = now + 0.05
                    executor.spin_once(timeout_sec=0.01)
                if rtf > 0.0:
                    wall_next += self.dt / rtf
                    while time.monotonic() < wall_next:
                        executor.spin_once(timeout_sec=max(0.0, wall_next - time.monotonic()))
            else:
                if rtf > 0.0:
                    wall_next += self.dt / rtf
                    while time.monotonic() < wall_next:
                        executor.spin_once(timeout_sec=max(0.0, wall_next - time.monotonic()))
                else:
                    executor.spin_once(timeout_sec=0.0)
                missed = self.n_cmd == n_before
            if j >= 0:
                missed_total += missed
                self._log(t, p_f, v_f, self.u, missed)
                if self.plant is None:
                    self.p, self.v = zoh_step(self.p, self.v, self.u, self.dt, g["tau_hat"], g["k_hat"])
                else:
                    self.plant.command(t, self.u)
                    self._advance_true_plant(t + self.dt)
            i += 1
        if missed_total:
            self.get_logger().warning(f"{missed_total} scenario tick(s) without a fresh command")
        summary = (f"run summary: {max(i - self.i0, 0)} scenario ticks, {missed_total} without a fresh command, "
                   f"{self.bad_cmds} non-finite command(s) received (applied as 0.0)")
        if self.bad_cmds:
            self.get_logger().warning(summary)
        else:
            self.get_logger().info(summary)
        return 0

    def _stamps_until(self, t_end):
        """Odometry stamps in ``(.., t_end]`` not taken yet (``odom_rate`` of its own, else one per tick)."""
        g = self.cfg
        out = []
        if g["odom_rate"] > 0.0:
            while self._next_stamp_index / g["odom_rate"] <= t_end + 1e-12:
                out.append(self._next_stamp_index / g["odom_rate"])
                self._next_stamp_index += 1
        else:
            while self._next_stamp_index * self.dt - g["odom_latency"] <= t_end + 1e-12:
                out.append(self._next_stamp_index * self.dt - g["odom_latency"])
                self._next_stamp_index += 1
        return out

    def _advance_true_plant(self, t_end):
        """Integrate the true plant to ``t_end``, taking the odometry at each stamp on the way."""
        for stamp in self._stamps_until(t_end):
            if stamp <= self.plant.t:
                p, v = self.plant.before_start(stamp) if stamp <= 0.0 else (self.plant.p, self.plant.v)
            else:
                self.plant.advance(stamp)
                p, v = self.plant.p, self.plant.v
            self._odom_queue.append((stamp, p, v))
        self.plant.advance(t_end)
        self.p, self.v = self.plant.p, self.plant.v

    def _publish_stale_odometry(self, t, t_ns):
        """Publish, stamped with their own times, the odometry messages that have arrived by ``t``."""
        if t == 0.0:
            self._advance_true_plant(0.0)
        latency = self.cfg["odom_latency"]
        due = [m for m in self._odom_queue if m[0] + latency <= t + 1e-12]
        self._odom_queue = [m for m in self._odom_queue if m[0] + latency > t + 1e-12]
        if due:
            # only the newest: the node's executor may run its tick after taking one message of
            # a burst, and the newest is the one the robot's odometry would leave it with
            stamp, p, v = max(due)
            stamp_ns = t_ns - int(round((t - stamp) * 1e9))
            self.ego_pub.publish(self._odom(stamp_ns, "limo_1/base_link", *self._measure(p, v)))

    def _log(self, t, p_f, v_f, u, missed):
        if self.log is None:
            return
        nonfinite = self.u_nonfinite and not math.isnan(u)  # the final tick (u = nan) applies nothing
        for key, val in (("t", t), ("p", self.p), ("v", self.v), ("p_f", p_f), ("v_f", v_f), ("u", u), ("missed", missed),
                         ("p_meas", self.meas[0]), ("v_meas", self.meas[1]), ("nonfinite", nonfinite)):
            self.log[key].append(val)

    def close(self):
        self.write_log()

    def write_log(self):
        path = self.cfg["log_path"]
        if path and self.log is not None:
            arrays = {k: np.asarray(v) for k, v in self.log.items()}
            arrays["missed"] = arrays["missed"].astype(bool)
            arrays["nonfinite"] = arrays["nonfinite"].astype(bool)
            np.savez(path, **arrays)


def main(argv=None) -> int:
    """Entry point (``safefilter limo-sim --ros-args -p lockstep:=true ...``)."""
    return run_node(LimoSim, list(sys.argv[1:] if argv is None else argv), executor_kind="single_threaded",
                    program="limo-sim", drive=LimoSim.run)


if __name__ == "__main__":
    sys.exit(main())
