#!/usr/bin/env python3
"""The front robot from the lidar vs from its odometry, closed loop through limo-sim, with range noise.

    python bench/scan_front.py [--noise 0 0.005 0.01 0.02] [--seeds 3]

Each row: the paper scenario (15 s) in ``robust`` mode (box ``tau in [0.1, 0.3], k in [1.2, 1.4]``),
``safety_filter`` + ``limo-sim`` in lock step over Fast DDS on loopback (``tests/ros/helpers.closed_loop``),
the front robot from its odometry or from the emulator's LaserScan (``front_source: scan``,
``scan_offset = front_length/2``) with Gaussian range noise of the given standard deviation (one run
per seed; the worst figure over the seeds). Prints the markdown table in docs/results.md
("The node: front from odometry or lidar"). Domain: ``179 + SAFEFILTER_TEST_DOMAIN_OFFSET``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "ros"))
from helpers import closed_loop, run_figures  # noqa: E402

from safefilter import PAPER  # noqa: E402

ROBUST = {"mode": "robust", "tau_lo": 0.1, "tau_hi": 0.3, "k_lo": 1.2, "k_hi": 1.4}
FRONT_LENGTH = 0.322


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise", type=float, nargs="*", default=[0.0, 0.005, 0.01, 0.02])
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)
    domain = 179 + int(os.environ.get("SAFEFILTER_TEST_DOMAIN_OFFSET", "0"))
    n = int(round(PAPER.params.T / PAPER.params.dt))
    sim = {"duration": PAPER.params.T, "front_length": FRONT_LENGTH}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        def run(name, node_params, sim_params):
            d = Path(tmp) / name
            d.mkdir()
            bag, log = closed_loop(d, domain, node_params, sim_params)
            return run_figures(bag, log, n, PAPER.params.delta, PAPER.params.xi), bool(log["missed"].any())

        f, missed = run("odometry", ROBUST, sim)
        rows.append(("odometry", "-", f, missed))
        for noise in args.noise:
            seeds = range(args.seeds) if noise > 0.0 else range(1)
            worst = None
            any_missed = False
            for seed in seeds:
                f, missed = run(f"scan_{noise}_{seed}", {**ROBUST, "front_source": "scan", "scan_offset": FRONT_LENGTH / 2},
                                {**sim, "scan_noise": noise, "scan_seed": seed})
                any_missed |= missed
                worst = f if worst is None else {k: max(worst[k], f[k]) for k in f}
            rows.append(("scan", f"{noise:g}" + (f" ({len(seeds)} seeds)" if noise > 0.0 else ""), worst, any_missed))
    print("| front source | range noise [m] | max gap error [m] | max front-speed error from s = 1 s [m/s] | max c [m] | ERROR ticks | ticks lost |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for src, noise, f, missed in rows:
        print(f"| {src} | {noise} | {f['gap_err']:.2e} | {f['speed_err']:.4f} | {f['max_c']:+.4f} | {f['errors']} | "
              f"{'yes' if missed else 0} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
