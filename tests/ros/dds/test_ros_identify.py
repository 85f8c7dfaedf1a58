"""limo-sim's odometry noise and non-finite command reporting, and ``safefilter identify`` / ``plot`` on real runs.

limo-sim and safety_filter run as two processes over real DDS (loopback, private
domain, sim time, lock step) on topics that are not the defaults; identification
and plotting then read the node's own bag and the emulator's log, with the
topics found from the bag.
"""

import math
import re
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import closed_loop, domain, participant, start, stop, wait_exit


DOMAIN = domain(66)
TAU, K = 0.2, 1.1  # the emulated plant: not the node's model (0.3, 1.2)
TOPICS = {"ego_odom_topic": "/robot1/odom", "front_odom_topic": "/robot2/odom", "cmd_vel_topic": "/robot1/cmd"}


@pytest.fixture(scope="module")
def ros():
    yield from participant(DOMAIN, "test_identify_client")


def _sim_alone(tmp_path, name, params, timeout=60.0):
    """limo-sim without a node, as fast as it can run; returns (exit code, log text, npz)."""
    log_path = tmp_path / f"{name}.npz"
    proc = start("safefilter.ros.limo_sim", {"wait_for_node": False, "real_time_factor": 0.0, "duration": 2.0,
                                         "log_path": str(log_path), **params}, DOMAIN, tmp_path / f"{name}.log")
    try:
        rc = wait_exit(proc, timeout)
    finally:
        stop(proc)
    text = (tmp_path / f"{name}.log").read_text()
    return rc, text, (dict(np.load(log_path)) if log_path.exists() else None)


def test_limo_sim_odometry_noise_is_uniform_bounded_and_seeded(tmp_path):
    w_v, w_p = 0.01, 0.005
    params = {"odom_noise_v": w_v, "odom_noise_p": w_p, "seed": 3}
    rc, text, a = _sim_alone(tmp_path, "a", params)
    assert rc == 0, text
    _, _, b = _sim_alone(tmp_path, "b", params)
    _, _, c = _sim_alone(tmp_path, "c", {**params, "seed": 4})
    e_v, e_p = a["v_meas"] - a["v"], a["p_meas"] - a["p"]
    assert len(e_v) == 21
    assert np.all(np.abs(e_v) <= w_v) and np.all(np.abs(e_p) <= w_p)
    # spread over the whole interval, both signs (21 draws: P(all |e| < 0.7 w) = 0.7^21 ~ 1e-3)
    assert np.max(np.abs(e_v)) > 0.7 * w_v and np.max(np.abs(e_p)) > 0.7 * w_p
    assert (e_v > 0).any() and (e_v < 0).any()
    assert abs(np.corrcoef(e_v, e_p)[0, 1]) < 0.8  # independent draws, not one noise scaled twice
    np.testing.assert_array_equal(a["v_meas"], b["v_meas"])  # same seed, same noise
    np.testing.assert_array_equal(a["p_meas"], b["p_meas"])
    assert not np.array_equal(a["v_meas"], c["v_meas"])
    np.testing.assert_array_equal(a["v"], c["v"])  # the plant itself is noise-free
    # without noise the published odometry is the state, bit for bit
    _, _, d = _sim_alone(tmp_path, "d", {})
    np.testing.assert_array_equal(d["v_meas"], d["v"])
    np.testing.assert_array_equal(d["p_meas"], d["p"])


def test_limo_sim_refuses_a_negative_noise_bound(tmp_path):
    rc, text, _ = _sim_alone(tmp_path, "bad", {"odom_noise_v": -0.1})
    assert rc == 2 and "odom_noise_v must be a finite number >= 0" in text
    # the real robot's conditions are checked the same way
    rc, text, _ = _sim_alone(tmp_path, "bad_delay", {"cmd_delay": -0.01})
    assert rc == 2 and "cmd_delay must be a finite number >= 0" in text


def test_limo_sim_logs_and_summarises_non_finite_commands(ros, tmp_path):
    """Defect 6: a non-finite command was counted and applied as 0 without any report."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    node, ex = ros
    pub = node.create_publisher(Twist, "/limo_1/cmd_vel", 10)
    # limo-sim waits until it sees this publisher and a reader of its odometry and clock, so that
    # no tick runs before discovery has matched the command (on a loaded machine that can take
    # longer than the whole run)
    readers = [node.create_subscription(Odometry, topic, lambda _msg: None, 10)
               for topic in ("/nan_test/ego_odom", "/nan_test/front_odom")]
    readers.append(node.create_subscription(Clock, "/clock", lambda _msg: None, 10))
    done = threading.Event()
    sent = []

    def send():
        # a pattern of period 90 ms against the simulator's 100 ms tick, so the latest command
        # at a tick drifts through both values (NaN every 2nd message at 20 Hz aliased: every
        # tick could see the same one)
        msg = Twist()
        while not done.is_set():
            msg.linear.x = math.nan if len(sent) % 3 == 0 else 0.3
            pub.publish(msg)
            sent.append(msg.linear.x)
            done.wait(0.03)

    thread = threading.Thread(target=send, daemon=True)
    thread.start()
    try:
        rc, text, log = _sim_alone(tmp_path, "nan", {"real_time_factor": 1.0, "duration": 2.0, "start_time": 0.5,
                                                     "wait_for_node": True, "arm": False,
                                                     "ego_odom_topic": "/nan_test/ego_odom",
                                                     "front_odom_topic": "/nan_test/front_odom"})
    finally:
        done.set()
        thread.join()
        node.destroy_publisher(pub)
        for reader in readers:
            node.destroy_subscription(reader)
    assert rc == 0, text
    assert re.search(r"non-finite command nan on /limo_1/cmd_vel: applying 0\.0", text), text
    m = re.search(r"run summary: \d+ scenario ticks, \d+ without a fresh command, (\d+) non-finite command", text)
    assert m, text
    assert int(m.group(1)) > 0
    nonfinite = log["nonfinite"].astype(bool)
    assert nonfinite.any() and not nonfinite.all()
    assert np.all(log["u"][nonfinite] == 0.0)
    assert np.all(np.isfinite(log["u"][:-1]))


def _odometry_by_stamp(bag_path, topic):
    """``{header stamp ns: position x}`` of a topic, read straight from the bag with rosbags."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(bag_path) as reader:
        for conn, _, raw in reader.messages([c for c in reader.connections if c.topic == topic]):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            out[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg.pose.pose.position.x
    return out


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_identify_and_plot_a_closed_loop_run_on_other_topics(tmp_path, noise, capsys, monkeypatch):
    from safefilter.tools.plot import plot_main
    from safefilter.tools.identify import main as identify_main

    sim = {"duration": 8.0, "tau_hat": TAU, "k_hat": K, "v0": 0.0, "odom_noise_v": noise, "odom_noise_p": noise,
           "seed": 5, **TOPICS}
    # v0 = 0: limo-sim's frozen pre-roll (speed held, command 0) is then the plant at rest, not an outlier
    bag, log = closed_loop(tmp_path, DOMAIN, {"mode": "hocbf", "diagnostics_topic": "/robot1/diag", **TOPICS}, sim)
    assert bag["topics"]["ego"].name == "/robot1/odom" and bag["topics"]["diagnostics"].name == "/robot1/diag"
    if noise:
        assert np.max(np.abs(log["v_meas"] - log["v"])) > 0.5 * noise

    bound = ["--noise-bound", str(noise)]
    for source in (tmp_path / "sim_log.npz", tmp_path / "run_bag"):
        out = tmp_path / f"id_{source.stem}"
        assert identify_main([str(source), *bound, "--out", str(out)]) == 0
        printed = capsys.readouterr().out
        p = yaml.safe_load((out / "identified.yaml").read_text())["safety_filter"]["ros__parameters"]
        assert p["tau_lo"] <= TAU <= p["tau_hi"] and p["k_lo"] <= K <= p["k_hi"], (source, p)
        if noise == 0.0:
            assert abs(p["tau"] / TAU - 1.0) < 1e-6 and abs(p["k"] / K - 1.0) < 1e-6, (source, p)
        else:
            tau_ci = [float(x) for x in re.search(r"tau = \S+ s, 95% interval \[(\S+), (\S+)\]", printed).groups()]
            k_ci = [float(x) for x in re.search(r"k   = \S+, 95% interval \[(\S+), (\S+)\]", printed).groups()]
            assert tau_ci[0] <= TAU <= tau_ci[1] and k_ci[0] <= K <= k_ci[1], printed
            assert abs(p["tau"] / TAU - 1.0) < 0.05 and abs(p["k"] / K - 1.0) < 0.02, (source, p)
        if source.name == "run_bag":
            assert "ego odometry /robot1/odom (matches the safety_filter's reported p" in printed
            assert "commands /robot1/cmd (carries the safety_filter's u" in printed
            assert "header stamps" in printed

    # the plot: topics from the bag, and the curves are the bag's odometry (ego and front not swapped)
    import safefilter.tools.figures as figures

    drawn = {}
    real_save = figures._save

    def spy(fig, path):
        drawn[str(path).rsplit("/", 1)[-1]] = {line.get_label(): np.asarray(line.get_ydata(), float)
                                               for ax in fig.axes for line in ax.get_lines()}
        return real_save(fig, path)

    monkeypatch.setattr(figures, "_save", spy)
    assert plot_main([str(tmp_path / "run_bag"), "--out", str(tmp_path / "fig")]) == 0
    assert "diagnostics: /robot1/diag (holds the safety_filter status)" in capsys.readouterr().out
    armed = bag["armed"]
    ego = _odometry_by_stamp(tmp_path / "run_bag", "/robot1/odom")
    front = _odometry_by_stamp(tmp_path / "run_bag", "/robot2/odom")
    stamps = np.round(bag["ego_stamp"][armed] * 1e9).astype(np.int64)
    np.testing.assert_array_equal(drawn["positions.png"]["p (ego)"], [ego[s] for s in stamps])
    np.testing.assert_array_equal(drawn["positions.png"][r"$p_\mathrm{front}$"], [front[s] for s in stamps])
    assert len(stamps) >= 80


def test_identified_yaml_is_loaded_by_the_nodes_params_file(ros, tmp_path):
    from rclpy.parameter_client import AsyncParameterClient

    from safefilter.tools.identify import main as identify_main
    from tests.bagfiles import plant_run

    t, v, v_meas, u = plant_run(TAU, K, 0.1, 150, v0=0.5, seed=1, noise=0.002)
    np.savez(tmp_path / "log.npz", t=t, v=v, v_meas=v_meas, u=np.append(u, np.nan))
    assert identify_main([str(tmp_path / "log.npz"), "--noise-bound", "0.002", "--out", str(tmp_path)]) == 0
    p = yaml.safe_load((tmp_path / "identified.yaml").read_text())["safety_filter"]["ros__parameters"]
    node, ex = ros
    # as the README says: the robot's file, then the identified plant over it
    limo_yaml = Path(__file__).resolve().parents[3] / "config" / "limo.yaml"
    proc = start("safefilter.ros.node", {}, DOMAIN, tmp_path / "node.log",
                 extra_args=["--params-file", str(limo_yaml), "--params-file", str(tmp_path / "identified.yaml"),
                             "-p", "mode:=robust"])
    try:
        client = AsyncParameterClient(node, "safety_filter")
        assert client.wait_for_services(timeout_sec=30.0), (tmp_path / "node.log").read_text()
        names = ["tau", "k", "tau_lo", "tau_hi", "k_lo", "k_hi", "mode"]
        future = client.get_parameters(names)
        ex.spin_until_future_complete(future, timeout_sec=10.0)
        values = future.result().values
        assert [x.double_value for x in values[:6]] == [p[n] for n in names[:6]]
        assert values[6].string_value == "robust"
        assert proc.poll() is None, "node died"
    finally:
        rc = stop(proc)
    assert rc == 0, (tmp_path / "node.log").read_text()
