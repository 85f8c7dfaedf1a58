"""Inside the node, no transport: one timer callback of the filter node vs the relay's (in this process).

``SafetyFilterNode._on_tick`` = ``SafetyLogic.tick`` (the filter step, input
checks, the diagnostics values) + publishing the ``Twist`` and, at the default
``diagnostics_period`` (1 s) on these unchanging ticks, no ``DiagnosticArray``;
with ``diagnostics_period: 0`` the (reused) ``DiagnosticArray`` every tick
(no subscriber: serialisation, no delivery).
"""

from __future__ import annotations

import os

import pytest

rclpy = pytest.importorskip("rclpy")

from _common import run  # noqa: E402


@pytest.fixture(scope="module")
def ctx():
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    c = rclpy.Context()
    rclpy.init(context=c, domain_id=181)
    yield c
    rclpy.shutdown(context=c)


def _filter_node(ctx, **params):
    from rclpy.parameter import Parameter

    from safefilter.ros.node import SafetyFilterNode

    node = SafetyFilterNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    now = node._now_ns()
    node.logic.on_front(3.9, 0.1, now, now)
    node.logic.on_ego(1.2, 0.5, now, now)
    node.logic.request_arm(True)
    node._on_tick()
    assert node.logic.armed
    return node


@pytest.mark.parametrize("period", [1.0, 0.0])
def test_filter_on_tick(benchmark, ctx, period):
    node = _filter_node(ctx, diagnostics_period=period)
    node.timer.cancel()
    now = node._now_ns()

    def cb():  # keep the inputs fresh, as the subscriptions would
        node.logic.ego.received_ns = node.logic.front.received_ns = now
        node._on_tick()

    try:
        run(benchmark, cb, group="node-tick", rounds=2000, iterations=1, warmup=100,
            what="filter node _on_tick (tick + Twist; diagnostics 1/s)" if period else
            "filter node _on_tick (tick + Twist + DiagnosticArray every tick)")
    finally:
        node.destroy_node()


def test_filter_logic_tick(benchmark, ctx):
    node = _filter_node(ctx)
    node.timer.cancel()
    logic, now = node.logic, node._now_ns()
    try:
        run(benchmark, lambda: logic.tick(now), group="node-tick", rounds=2000, iterations=1, warmup=100,
            what="SafetyLogic.tick only (no messages)")
    finally:
        node.destroy_node()


def test_relay_on_tick(benchmark, ctx):
    from e2e_nodes import RelayNode

    node = RelayNode.__new__(RelayNode)
    rclpy.node.Node.__init__(node, "relay_tick", context=ctx)
    from geometry_msgs.msg import Twist

    node.pub = node.create_publisher(Twist, "/limo_1/cmd_vel", 10)
    node.v = 0.3
    try:
        run(benchmark, node._on_tick, group="node-tick", rounds=2000, iterations=1, warmup=100,
            what="relay _on_tick (Twist only)", baseline=True)
    finally:
        node.destroy_node()
