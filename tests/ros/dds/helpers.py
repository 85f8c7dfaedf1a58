"""Process helpers for the ROS 2 tests: every process runs on loopback in its own domain and is stopped by its handle."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

PY = sys.executable

#: Added to every test's domain id, so that several checkouts can run their ROS
#: tests at once on one machine without hearing each other (0 by default).
DOMAIN_OFFSET = int(os.environ.get("SAFEFILTER_TEST_DOMAIN_OFFSET", "0"))


def domain(base: int) -> int:
    """The ROS domain id a test uses: its own ``base`` plus :data:`DOMAIN_OFFSET`."""
    return base + DOMAIN_OFFSET


def ros_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def ros_args(params: dict) -> list[str]:
    out = ["--ros-args"]
    for name, value in params.items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, str) and value == "":
            value = "''"
        out += ["-p", f"{name}:={value}"]
    return out


def start(module: str, params: dict, domain_id: int, log_path, extra_args=()) -> subprocess.Popen:
    """Start ``python -m module --ros-args -p ... [extra_args]`` with stdout/stderr to ``log_path``."""
    log = open(log_path, "w")
    proc = subprocess.Popen(
        [PY, "-m", module, *ros_args(params), *extra_args],
        env=ros_env(domain_id),
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    proc._log_file = log  # closed in stop()
    return proc


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT (clean shutdown: bags get closed), wait, then SIGKILL if needed. Returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    log = getattr(proc, "_log_file", None)
    if log:
        log.close()
    return proc.returncode


def wait_exit(proc: subprocess.Popen, timeout: float) -> int | None:
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        return None


def wait_for(predicate, timeout: float, interval: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


def closed_loop(tmp_path, domain_id: int, node_params: dict, sim_params: dict, timeout: float = 90.0, before_sim=None):
    """Run ``safety_filter`` (recording a bag) against ``limo-sim`` in lock step until the sim exits.

    ``before_sim()``: called after the node was started, before the emulator is.
    Returns ``(bag, log)``: :func:`safefilter.ros.bag.read_bag` of the node's bag and the sim's ``.npz`` log.
    The node publishes its diagnostics every tick (``diagnostics_period: 0.0``) unless ``node_params``
    says otherwise, so the bag holds every tick's values.
    """
    import numpy as np

    from safefilter.ros.bag import read_bag

    bag_path = tmp_path / "run_bag"
    log_path = tmp_path / "sim_log.npz"
    node = start(
        "safefilter.ros.node",
        {"use_sim_time": True, "record_path": str(bag_path), "diagnostics_period": 0.0, **node_params},
        domain_id,
        tmp_path / "node.log",
    )
    sim = None
    try:
        if before_sim is not None:
            before_sim()
        sim = start(
            "safefilter.ros.limo_sim",
            {"lockstep": True, "real_time_factor": 0.0, "log_path": str(log_path), **sim_params},
            domain_id,
            tmp_path / "sim.log",
        )
        rc = wait_exit(sim, timeout)
        assert rc == 0, f"limo-sim exit code {rc}: {(tmp_path / 'sim.log').read_text()}"
    finally:
        if sim is not None:
            stop(sim)
        node_rc = stop(node)
    assert node_rc == 0, f"safety_filter exit code {node_rc}: {(tmp_path / 'node.log').read_text()}"
    log = dict(np.load(log_path))
    return read_bag(bag_path), log


def run_figures(bag, log, n: int, delta: float = 1.0, xi: float = 1.0) -> dict:
    """Figures of a closed-loop run over its first ``n`` armed ticks: ``gap_err`` (largest
    |node's gap - odometry gap|), ``speed_err`` (largest |node's v_f - true v_f| from s = 1 s on),
    ``max_c`` (largest ``delta - xi*(p_f - p)`` of the emulator's states) and ``errors`` (ERROR ticks)."""
    import numpy as np

    a = bag["armed"]
    arm = {k: v[a] for k, v in bag.items() if isinstance(v, np.ndarray) and v.shape == a.shape}
    true_gap = (log["p_f"] - log["p"])[:n]
    late = arm["s"][:n] >= 1.0 - 1e-9
    c = delta - xi * (log["p_f"] - log["p"])
    return {
        "gap_err": float(np.abs(arm["gap"][:n] - true_gap).max()),
        "speed_err": float(np.abs(arm["v_f"][:n] - log["v_f"][:n])[late].max()),
        "max_c": float(c.max()),
        "errors": int((arm["level"][:n] == 2).sum()),
    }


def participant(domain_id: int, name: str):
    """A ROS 2 participant of the test process in ``domain_id`` on loopback: yields ``(node, executor)``
    and cleans up after. For a module fixture: ``yield from participant(DOMAIN, "client")``."""
    import pytest
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    mp = pytest.MonkeyPatch()
    mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    mp.setenv("ROS_DOMAIN_ID", str(domain_id))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        mp.undo()
