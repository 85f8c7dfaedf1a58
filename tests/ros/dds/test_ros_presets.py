"""The node's ``preset`` parameter over real DDS: it sets mode and parameters at start-up, explicit
parameters override it, it is read-only, and adaptive mode without exact rows does not start."""

import pytest
from helpers import domain, participant, start, stop, wait_exit

from rclpy.parameter_client import AsyncParameterClient

from safefilter.cruise.presets import preset

DOMAIN = domain(71)


@pytest.fixture(scope="module")
def ros():
    yield from participant(DOMAIN, "preset_client")


def _wait(ex, future, timeout=180.0):  # the node answers once its tick is compiled (first run) or loaded
    ex.spin_until_future_complete(future, timeout_sec=timeout)
    assert future.done(), "no answer from safety_filter"
    return future.result()


def test_preset_sets_the_node_parameters_and_explicit_ones_win(ros, tmp_path):
    node, ex = ros
    log = tmp_path / "node.log"
    proc = start("safefilter.ros.node", {"preset": "learned", "alpha1": 5.0}, DOMAIN, log)
    try:
        client = AsyncParameterClient(node, "safety_filter")
        assert client.wait_for_services(timeout_sec=60.0), log.read_text()
        names = ["mode", "sampling", "nominal", "block", "horizon_rows", "alpha1", "preset"]
        values = _wait(ex, client.get_parameters(names)).values
        got = dict(zip(names, (v.string_value or v.integer_value or v.double_value for v in values)))
        params, mode = preset("learned", alpha1=5.0)
        assert got == {"mode": mode, "sampling": params.sampling, "nominal": params.nominal, "block": params.block,
                       "horizon_rows": params.horizon_rows, "alpha1": 5.0, "preset": "learned"}
        described = _wait(ex, client.describe_parameters(["preset"])).descriptors
        assert described[0].read_only and "docs/presets.md" in described[0].description
    finally:
        stop(proc)


def test_adaptive_without_exact_rows_does_not_start(tmp_path):
    log = tmp_path / "node.log"
    proc = start("safefilter.ros.node", {"mode": "adaptive", "sampling": "continuous"}, DOMAIN, log)
    try:
        code = wait_exit(proc, 60.0)
    finally:
        stop(proc)
    assert code not in (None, 0)
    assert "sampling='exact'" in log.read_text()
