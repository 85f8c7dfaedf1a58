"""mode adaptive through the node and limo-sim over DDS: the learned box in the diagnostics holds the
plant and shrinks; a plant outside the prior box is falsified (fallback + ERROR) and the
``~/reset_model`` service lets the node learn again."""

from __future__ import annotations

from helpers import closed_loop, domain, start, stop, wait_for

from safefilter.names import ERROR, OK

DOMAIN = domain(69)
PRIOR = {"mode": "adaptive", "sampling": "exact", "tau_lo": 0.05, "tau_hi": 0.5, "k_lo": 0.8, "k_hi": 2.0,
         "u_min": 0.0, "v_noise_bound": 0.002, "p_noise_bound": 0.002}
NOISE = {"odom_noise_v": 0.002, "odom_noise_p": 0.002}


def _diagnostics(bag_path):
    """Every recorded safety_filter status of the bag as a dict of its key/values (strings)."""
    from rosbags.rosbag2 import Reader

    from safefilter.ros.bag import _diag_values, _typestore

    store, out = _typestore(), []
    with Reader(bag_path) as reader:
        for conn, _t, raw in reader.messages():
            if conn.msgtype == "diagnostic_msgs/msg/DiagnosticArray":
                values = _diag_values(store.deserialize_cdr(raw, conn.msgtype))
                if values:
                    out.append(values)
    return out


def _sim_params(**plant):
    from safefilter.ros.limo_sim import DEFAULTS

    params = {"duration": 8.0, "front_v0": 0.2, **plant}
    # the emulator's odometry noise, where this emulator has it (branch order of the merge)
    params.update({k: v for k, v in NOISE.items() if k in DEFAULTS})
    return params


def test_adaptive_learns_the_plant_over_dds(tmp_path):
    closed_loop(tmp_path, DOMAIN, PRIOR, _sim_params(tau_hat=0.1, k_hat=1.4))
    diags = [d for d in _diagnostics(tmp_path / "run_bag") if d.get("armed") == "True"]
    assert len(diags) > 50
    assert all(int(d["level"]) == OK for d in diags)
    last = {k: float(diags[-1][k]) for k in ("tau_lo", "tau_hi", "k_lo", "k_hi")}
    assert last["tau_lo"] <= 0.1 <= last["tau_hi"] and last["k_lo"] <= 1.4 <= last["k_hi"]
    assert last["k_hi"] - last["k_lo"] < 0.1
    assert diags[-1]["model_falsified"] == "False"


def test_falsified_plant_gives_error_and_the_fallback_over_dds(tmp_path):
    closed_loop(tmp_path, DOMAIN, PRIOR, _sim_params(tau_hat=0.1, k_hat=3.0, duration=3.0))
    diags = [d for d in _diagnostics(tmp_path / "run_bag") if d.get("armed") == "True"]
    flagged = [i for i, d in enumerate(diags) if d.get("model_falsified") == "True"]
    assert flagged and flagged[0] <= 50, "k = 3 (outside k_hi = 2) not flagged within 50 ticks"
    assert all(int(d["level"]) == ERROR and float(d["u"]) == 0.0 for d in diags[flagged[0]:])
    assert "falsified" in diags[flagged[0]]["message"]


def test_reset_model_service_answers(tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    node_proc = start("safefilter.ros.node", PRIOR, DOMAIN, tmp_path / "node.log")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    try:
        node = rclpy.create_node("reset_client", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        client = node.create_client(Trigger, "/safety_filter/reset_model")
        assert wait_for(lambda: client.wait_for_service(timeout_sec=0.5), 30.0), (tmp_path / "node.log").read_text()
        future = client.call_async(Trigger.Request())
        ex.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done() and future.result().success
        assert "prior box" in future.result().message
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        rc = stop(node_proc)
    assert rc == 0, (tmp_path / "node.log").read_text()
