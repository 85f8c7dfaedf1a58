"""End to end through ROS 2: odometry in, ``cmd_vel`` out, two processes (rclpy, Fast DDS, loopback only).

What "latency" is here. The filter node publishes on a ``1/dt`` timer, so
from the wall clock the delay from an odometry message to "a" command is
anything in ``[transport, dt + transport]`` and says nothing about the node.
With ``publish_on: timer`` the benchmark therefore drives it under
sim time, as ``limo-sim``'s lock step does: per round the driver (this
process) publishes the front odometry (setup, untimed), then, timed, the ego
odometry and ``/clock`` advanced by ``dt``, and spins until the ``cmd_vel``
computed on that tick arrives (the closed-loop test checks that the tick at
``t_i`` uses the odometry stamped ``t_i``). The timed interval is therefore
ego odometry send -> command computed from it received, one process hop
each way, with the node's executor, timer and tick in between.

Compared in the same run, each in its own process and ``ROS_DOMAIN_ID``, in two groups:

- ``e2e`` (publish on a timer): ``relay-timer``, the same structure as the
  filter (sim-time timer at ``1/dt`` publishes the latest value) but no
  filtering, the baseline; ``filter-timer``: ``SafetyFilterNode`` (hocbf,
  numba, ``publish_on: timer``), armed;
- ``e2e-ego`` (publish on receipt of the ego odometry): ``relay-odom``, which
  forwards the ego speed as ``cmd_vel`` on receipt (pure transport: the floor),
  the baseline; ``filter-ego``: ``SafetyFilterNode`` with ``publish_on: ego``.

each spun by ``SingleThreadedExecutor`` and by ``rclpy.experimental.EventsExecutor``
(driven by ``spin_once``, :func:`safefilter.ros.node.spin`). The filter runs at
its default ``diagnostics_period`` (1 s: ``/diagnostics`` on changes and once a second).
"""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402

from _common import Participant, spin_until, start_node, stop_node  # noqa: E402

from safefilter.ros.node import ARM_QOS  # noqa: E402

HERE = Path(__file__).parent
EGO, FRONT, CMD, ARM = "/limo_1/odometry/filtered", "/limo_2/odometry/filtered", "/limo_1/cmd_vel", "/limo_1/safety_filter/arm"
DT_NS = 100_000_000
ROUNDS = int(os.environ.get("BENCH_E2E_ROUNDS", "1000"))
WARMUP = 200

CONFIGS = {  # name: (node kind, params, benchmark group, group baseline)
    "relay-timer": ("relay", {"publish_on": "timer", "use_sim_time": True, "dt": 0.1}, "e2e", True),
    "filter-timer": ("filter", {"use_sim_time": True, "mode": "hocbf", "backend": "numba", "dt": 0.1,
                                "publish_on": "timer"}, "e2e", False),
    "relay-odom": ("relay", {"publish_on": "odom", "use_sim_time": True}, "e2e-ego", True),
    "filter-ego": ("filter", {"use_sim_time": True, "mode": "hocbf", "backend": "numba", "dt": 0.1,
                              "publish_on": "ego"}, "e2e-ego", False),
}
DOMAIN_BASE = 171


def _start(kind, executor, params, domain, log_path):
    return start_node([str(HERE / "e2e_nodes.py"), kind, executor], params, domain, log_path)


class Driver(Participant):
    """The measuring side: publishes odometry and /clock, receives cmd_vel (own context, own domain)."""

    def __init__(self, domain):
        super().__init__(domain, "e2e_driver")
        self.ego_pub = self.node.create_publisher(Odometry, EGO, 10)
        self.front_pub = self.node.create_publisher(Odometry, FRONT, 10)
        self.clock_pub = self.node.create_publisher(Clock, "/clock", 10)
        self.arm_pub = self.node.create_publisher(Bool, ARM, ARM_QOS)
        self.node.create_subscription(Twist, CMD, self._on_cmd, 10)
        self.got = 0
        self.last_u = math.nan
        self.t_ns = 1_000_000_000
        self.i = 0
        self.ego, self.front, self.clock = Odometry(), Odometry(), Clock()
        self.misses = 0

    def _on_cmd(self, msg):
        self.got += 1
        self.last_u = msg.linear.x

    def _stamp(self, msg):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.t_ns, 1_000_000_000)

    def setup_round(self):
        """Untimed: advance the tick, publish the front odometry of it."""
        self.i += 1
        self.t_ns += DT_NS
        t = self.t_ns * 1e-9
        self.front.pose.pose.position.x = 4.0 + 0.1 * t
        self.front.twist.twist.linear.x = 0.1
        self._stamp(self.front)
        self.front_pub.publish(self.front)

    def round_trip(self, timeout=1.0):
        """Timed: ego odometry + /clock out, wait for the cmd_vel of this tick."""
        want = self.got + 1
        t = self.t_ns * 1e-9
        self.ego.pose.pose.position.x = 1.0 + 0.1 * t
        self.ego.twist.twist.linear.x = 0.2 + 0.01 * (self.i % 10)
        self._stamp(self.ego)
        self.ego_pub.publish(self.ego)
        self.clock.clock.sec, self.clock.clock.nanosec = divmod(self.t_ns, 1_000_000_000)
        self.clock_pub.publish(self.clock)
        if not spin_until(self.ex, lambda: self.got >= want, timeout):
            self.misses += 1
            return
        # nothing else may arrive for this tick
        self.got = want

    def wait_connected(self, timeout=30.0):
        # the arm is sent once: the node's (volatile) arm subscription must be matched before it
        return spin_until(self.ex, lambda: self.node.count_subscribers(EGO) > 0 and self.node.count_publishers(CMD) > 0
                          and self.arm_pub.get_subscription_count() > 0, timeout)


@pytest.mark.parametrize("executor", ["single", "events"])
@pytest.mark.parametrize("config", list(CONFIGS))
def test_e2e(benchmark, tmp_path, config, executor):
    kind, params, group, is_base = CONFIGS[config]
    domain = DOMAIN_BASE + 2 * list(CONFIGS).index(config) + (executor == "events")
    proc = _start(kind, executor, params, domain, tmp_path / "node.log")
    drv = None
    try:
        drv = Driver(domain)
        assert drv.wait_connected(), (tmp_path / "node.log").read_text()
        # a first clock so the node's sim time is defined, then arm
        drv.setup_round()
        drv.arm_pub.publish(Bool(data=True))
        for i in range(WARMUP):
            drv.setup_round()
            drv.round_trip(timeout=1.0 if i < 20 else 0.2)
            if drv.misses >= 10 and drv.misses == i + 1:
                pytest.skip(f"{config}/{executor}: no cmd_vel in the first {i + 1} rounds "
                            f"(node log: {(tmp_path / 'node.log').read_text()[-300:]!r})")
        assert drv.misses < WARMUP // 10, f"{drv.misses} warm-up misses: {(tmp_path / 'node.log').read_text()}"
        drv.misses = 0
        if kind == "filter":
            # armed and filtering: the command differs from the fallback 0.0
            assert drv.last_u > 0.0, drv.last_u
        benchmark.group = group
        benchmark.extra_info.update(
            what=f"{config} ({'SingleThreadedExecutor' if executor == 'single' else 'EventsExecutor'})",
            iterations=1, executor=executor, config=config,
            baseline=(is_base and executor == "single"))
        benchmark.pedantic(drv.round_trip, setup=drv.setup_round, rounds=ROUNDS, iterations=1)
        benchmark.extra_info["misses"] = drv.misses
        assert drv.misses <= ROUNDS // 100, f"{drv.misses} rounds without a command"
    finally:
        if drv is not None:
            drv.close()
        rc = stop_node(proc)
    assert rc in (0, -signal.SIGINT), (tmp_path / "node.log").read_text()
