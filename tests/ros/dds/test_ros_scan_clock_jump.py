"""safety_filter + limo-sim over real DDS under sim time: the front robot from the ego's lidar
(front_source: scan), and a restarted simulator (the clock jumps back)."""

import time

import numpy as np
import pytest
from helpers import closed_loop, domain, participant, run_figures, start, stop, wait_exit


from diagnostic_msgs.msg import DiagnosticArray

from safefilter import PAPER

from safefilter.tools.simulation import simulate

DOMAIN = domain(64)
DT = PAPER.params.dt
N = int(round(PAPER.params.T / DT))
#: The paper's model with the smallest box holding model and plant (README, safefilter compare).
ROBUST = {"mode": "robust", "tau_lo": 0.1, "tau_hi": 0.3, "k_lo": 1.2, "k_hi": 1.4}
FRONT_LENGTH = 0.322


def _armed(bag):
    a = bag["armed"]
    return {k: v[a] for k, v in bag.items() if isinstance(v, np.ndarray) and v.shape == a.shape}


def scan_run(tmp_path, noise=0.0, seed=0):
    """The paper scenario in robust mode, the front robot seen by the lidar of limo-sim."""
    node = {**ROBUST, "front_source": "scan", "scan_offset": FRONT_LENGTH / 2}
    sim = {"duration": PAPER.params.T, "front_length": FRONT_LENGTH, "scan_noise": noise, "scan_seed": seed}
    return closed_loop(tmp_path, DOMAIN, node, sim)


def test_scan_front_source_matches_odometry_gap_estimates_front_speed_and_keeps_robust_safe(tmp_path):
    for name in ("odometry", "scan"):
        (tmp_path / name).mkdir()
    odo_bag, odo_log = closed_loop(tmp_path / "odometry", DOMAIN, ROBUST, {"duration": PAPER.params.T})
    bag, log = scan_run(tmp_path / "scan")
    assert not log["missed"].any()
    f = run_figures(bag, log, N)
    odo = run_figures(odo_bag, odo_log, N)
    print(f"scan: {f}; odometry: {odo}")
    assert len(_armed(bag)["gap"]) >= N
    assert f["errors"] == 0, "a tick fell back after arming"
    # the node's gap from the lidar equals the odometry gap within 1 mm at every tick (float32 ranges)
    assert f["gap_err"] <= 1e-3
    # its front speed is within 0.02 m/s of the truth from 1 s after arming on
    assert f["speed_err"] <= 0.02
    # robust mode does not violate c <= 0 by more than the odometry-fed run
    assert max(f["max_c"], 0.0) <= max(odo["max_c"], 0.0) + 1e-9
    assert odo["max_c"] < 0.0 and f["max_c"] < 0.0


@pytest.fixture(scope="module")
def ros():
    yield from participant(DOMAIN, "diagnostics_listener")


def _listen(listener, record):
    """The node's diagnostics as they arrive: ``record(t, values, status)`` of each ``safety_filter``
    status (``t`` its stamp [s], ``values`` its key/values), in a list; and the subscription."""
    diags = []

    def on_diag(msg):
        for st in msg.status:
            if st.name == "safety_filter":
                t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                diags.append(record(t, {k.key: k.value for k in st.values}, st))

    return diags, listener.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 1000)


def test_simulator_restarted_mid_run_clock_jump_disarms_within_one_tick_then_the_new_run_matches_simulate(ros, tmp_path):
    listener, ex = ros
    diags, sub = _listen(listener, lambda t, kv, st: (t, kv.get("armed") == "True", float(kv.get("s", "nan")),
                                                      int(kv.get("clock_jumps", 0)), st.message))
    node = start("safefilter.ros.node", {"use_sim_time": True, "diagnostics_period": 0.0}, DOMAIN, tmp_path / "node.log")
    logs = []
    try:
        # our listener matched to the node's diagnostics before the first (short, lock-step) run
        end = time.monotonic() + 30.0
        while sub.get_publisher_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert sub.get_publisher_count() > 0, (tmp_path / "node.log").read_text()
        # run 0 in real time, stopped mid-run (1.5 s after arming); run 1 from the start, in lock step
        for run, (duration, rtf) in enumerate(((0.0, 1.0), (3.0, 0.0))):
            log_path = tmp_path / f"sim{run}.npz"
            sim = start("safefilter.ros.limo_sim", {"lockstep": True, "real_time_factor": rtf, "duration": duration,
                                                "log_path": str(log_path)}, DOMAIN, tmp_path / f"sim{run}.log")
            end = time.monotonic() + 60.0
            while sim.poll() is None and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
                if run == 0 and diags and diags[-1][1] and diags[-1][2] >= 1.5:
                    break
            rc = stop(sim) if run == 0 else wait_exit(sim, 5.0)
            stop(sim)
            assert rc == 0, (tmp_path / f"sim{run}.log").read_text()
            logs.append(dict(np.load(log_path)))
        for _ in range(50):
            ex.spin_once(timeout_sec=0.02)
    finally:
        listener.destroy_subscription(sub)
        node_rc = stop(node)
    node_log = (tmp_path / "node.log").read_text()
    assert node_rc == 0, node_log
    assert "jumped back" in node_log
    # the second run, armed again by its own emulator, is the paper scenario tick by tick
    ref = simulate(PAPER, mode="hocbf", controller=(PAPER.params.tau, PAPER.params.k))
    n = int(round(3.0 / DT))
    second = logs[1]
    assert not second["missed"].any()
    np.testing.assert_allclose(second["u"][:n], ref.u[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(second["p"], ref.p[: n + 1], rtol=0, atol=1e-9)
    # the jump: the first tick on the new time line is disarmed and counts the jump
    t = np.array([d[0] for d in diags])
    back = np.flatnonzero(np.diff(t) < 0)
    assert len(back) == 1, f"expected one backward jump of the node clock: {len(diags)} diagnostics, stamps {t[:3]} .. {t[-3:]}"
    k = int(back[0]) + 1
    assert diags[k - 1][1] and diags[k - 1][2] >= 1.5, "armed, mid-run, when the first emulator stopped"
    assert not diags[k][1] and diags[k][3] == 1
    # then it waits, is armed at the new scenario's start (clock 1.0 s) with s = 0, and runs
    after = diags[k:]
    first_armed = next(i for i, d in enumerate(after) if d[1])
    assert after[first_armed][2] == 0.0 and abs(after[first_armed][0] - 1.0) < 1e-9
    assert all(d[1] for d in after[first_armed:])
    assert all(d[2] >= 0.0 for d in diags if d[1]), "a negative s"


def test_scan_front_over_a_simulator_restart_without_the_lidar_gives_the_fallback_throughout(ros, tmp_path):
    """Run 0 with the lidar, stopped mid-run; run 1 (the clock back at 0) without it. No scan of run 0 may
    be used on run 1's time line, not even once its clock passes their receipt times again: every tick
    after the jump is the fallback, disarmed (run 1's emulator asks to arm), 'front scan missing'."""
    listener, ex = ros
    diags, sub = _listen(listener, lambda t, kv, st: (t, kv.get("armed") == "True", float(kv.get("s", "nan")),
                                                      st.level[0], st.message, float(kv.get("u", "nan"))))
    params = {"use_sim_time": True, "diagnostics_period": 0.0, "fallback_command": 0.0, "input_timeout": 0.5,
              **ROBUST, "front_source": "scan", "scan_offset": FRONT_LENGTH / 2}
    node = start("safefilter.ros.node", params, DOMAIN, tmp_path / "node.log")
    try:
        end = time.monotonic() + 30.0
        while sub.get_publisher_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert sub.get_publisher_count() > 0, (tmp_path / "node.log").read_text()
        runs = (({"real_time_factor": 1.0, "duration": 0.0}), ({"real_time_factor": 0.0, "duration": 4.0,
                                                                 "publish_scan": False}))
        for run, sim_params in enumerate(runs):
            sim = start("safefilter.ros.limo_sim", {"lockstep": True, "front_length": FRONT_LENGTH, **sim_params},
                        DOMAIN, tmp_path / f"sim{run}.log")
            end = time.monotonic() + 180.0  # a loaded machine: the emulator's start-up included
            while sim.poll() is None and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
                if run == 0 and diags and diags[-1][1] and diags[-1][2] >= 1.5:
                    break
            rc = stop(sim) if run == 0 else wait_exit(sim, 5.0)
            stop(sim)
            assert rc == 0, (tmp_path / f"sim{run}.log").read_text()
        for _ in range(50):
            ex.spin_once(timeout_sec=0.02)
    finally:
        listener.destroy_subscription(sub)
        node_rc = stop(node)
    node_log = (tmp_path / "node.log").read_text()
    assert node_rc == 0, node_log
    assert "jumped back" in node_log
    t = np.array([d[0] for d in diags])
    back = np.flatnonzero(np.diff(t) < 0)
    assert len(back) == 1, f"expected one backward jump of the node clock: stamps {t[:3]} .. {t[-3:]}"
    k = int(back[0]) + 1
    before, after = diags[:k], diags[k:]
    assert before[-1][1] and before[-1][2] >= 1.5 and before[-1][3] == 0, "armed and OK on the lidar, mid-run"
    # run 1's clock went past the last scan of run 0 by more than input_timeout
    assert after[-1][0] > before[-1][0] + 0.5 + DT, (before[-1][0], after[-1][0])
    for stamp, armed, _s, level, message, u in after:
        assert not armed and level == 2 and "front scan missing" in message and u == 0.0, (stamp, message)
