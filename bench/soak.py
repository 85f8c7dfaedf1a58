#!/usr/bin/env python3
"""Soak: ``safety_filter`` + ``limo-sim`` in lock step for many ticks; ticks lost and resident memory.

    python bench/soak.py                      # 36,000 ticks = an hour of robot time at dt = 0.1 s
    python bench/soak.py --ticks 5000 --sim-script /tmp/limo_sim_old.py   # e.g. an older emulator

Two processes over Fast DDS on loopback, under sim time, as in ``tests/ros``: the node at its
defaults (``publish_on: timer``, diagnostics 1/s, no bag) with ``--node-param name:=value``
extras, and ``limo-sim`` with ``lockstep:=true real_time_factor:=0`` (each tick waits for the
node's command; a tick whose command does not come within ``lockstep_timeout`` is counted as
lost by the emulator) and ``log_path`` empty. ``VmRSS`` of both processes is sampled from
``/proc/<pid>/status`` every ``--every`` seconds; the growth is the least-squares slope of RSS
against the emulator's tick count (``/clock`` is not subscribed here: ticks are interpolated
from the run's mean rate), fitted after the first 10% of the run (start-up allocations); the RSS columns are over that part.

Writes ``<out>/soak.csv`` (``wall_s, node_rss_kib, sim_rss_kib``; raw, not committed) and
prints a markdown summary (the figures in bench/README.md come from it). Domain:
``ROS_DOMAIN_ID = 180 + SAFEFILTER_TEST_DOMAIN_OFFSET``.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "ros" / "dds"))
from helpers import PY, ros_args, ros_env, stop  # noqa: E402

import subprocess  # noqa: E402


def rss_kib(pid: int) -> int | None:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    m = re.search(r"^VmRSS:\s+(\d+) kB", text, re.M)
    return int(m.group(1)) if m else None


def _start(argv, env, log_path):
    log = open(log_path, "w")
    proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    proc._log_file = log
    return proc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=36_000)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--every", type=float, default=1.0, help="RSS sample period [wall s]")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "soak")
    ap.add_argument("--sim-script", default="", help="run this file as the emulator instead of -m safefilter.ros.limo_sim")
    ap.add_argument("--node-param", action="append", default=[], help="name:=value for the node")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    domain = 180 + int(os.environ.get("SAFEFILTER_TEST_DOMAIN_OFFSET", "0"))
    env = ros_env(domain)

    node_args = ros_args({"use_sim_time": True})
    for p in args.node_param:
        node_args += ["-p", p]
    sim_params = {"lockstep": True, "real_time_factor": 0.0, "duration": args.ticks * args.dt, "log_path": "",
                  "lockstep_timeout": 0.5}
    sim_cmd = [PY, args.sim_script] if args.sim_script else [PY, "-m", "safefilter.ros.limo_sim"]
    node = _start([PY, "-m", "safefilter.ros.node", *node_args], env, args.out / "node.log")
    sim = None
    samples = []
    try:
        # the node up first (kernels compiled), so the run's samples are of the lock-step loop
        end = time.monotonic() + 120.0
        while "safety_filter up" not in (args.out / "node.log").read_text() and time.monotonic() < end:
            time.sleep(0.2)
        sim = _start([*sim_cmd, *ros_args(sim_params)], env, args.out / "sim.log")
        t0 = time.monotonic()
        next_sample = t0
        while sim.poll() is None:
            now = time.monotonic()
            if now >= next_sample:
                samples.append((now - t0, rss_kib(node.pid), rss_kib(sim.pid)))
                next_sample += args.every
            time.sleep(0.2)
        wall = time.monotonic() - t0
        sim_rc = sim.returncode
    finally:
        if sim is not None:
            stop(sim)
        node_rc = stop(node)
    sim_log = (args.out / "sim.log").read_text()
    with open(args.out / "soak.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wall_s", "node_rss_kib", "sim_rss_kib"])
        w.writerows(samples)
    m = re.search(r"(\d+) scenario ticks, (\d+) without a fresh command", sim_log)
    ticks, lost = (int(m.group(1)), int(m.group(2))) if m else (None, None)
    if ticks is None:  # an emulator without the summary line: its warning, if any
        w = re.search(r"(\d+) scenario tick\(s\) without a fresh command", sim_log)
        ticks, lost = args.ticks, (int(w.group(1)) if w else 0)

    arr = np.array([s for s in samples if s[1] and s[2]], dtype=float)
    rate = ticks / wall
    fit = arr[arr[:, 0] >= 0.1 * wall]
    print("| ticks | lost | wall [s] | ticks/s | process | RSS at 10% [MB] | RSS end [MB] | RSS max [MB] | growth [bytes/tick] |")
    print("|---:|---:|---:|---:|---|---:|---:|---:|---:|")
    for col, name in ((1, "safety_filter"), (2, "limo-sim")):
        slope = np.polyfit(fit[:, 0] * rate, fit[:, col] * 1024.0, 1)[0] if len(fit) >= 3 else float("nan")
        print(f"| {ticks} | {lost} | {wall:.0f} | {rate:.0f} | {name} | {fit[0, col] / 1024:.1f} | "
              f"{fit[-1, col] / 1024:.1f} | {fit[:, col].max() / 1024:.1f} | {slope:+.1f} |")
    print(f"(exit codes: limo-sim {sim_rc}, safety_filter {node_rc}; samples in {args.out / 'soak.csv'})")
    return 0 if sim_rc == 0 and node_rc == 0 and lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
