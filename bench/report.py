"""Markdown table from the pytest-benchmark JSON of bench/run.sh (needs the raw data: --benchmark-save-data).

    python bench/report.py bench/results/latest.json [--accuracy bench/results/accuracy.json] > table.md

Per row: median and p99 of the stored per-round times divided by the calls per
round (``iterations``) and, for ``run_ticks``, by the ticks per call
(``per``); ``ratio`` = this row's median / the median of the group's baseline
row (``baseline`` in extra_info) measured in the same run.
"""

from __future__ import annotations

import json
import sys

import numpy as np

GROUP_TITLES = {
    "proj-1d": "Projection, 1 input (box + 1 row), from Python",
    "proj-2x4": "Projection, n=2, m=4, from Python",
    "proj-6x8": "Projection, n=6, m=8, from Python",
    "tick-py": "Whole cruise tick from Python",
    "tick-loop": "Whole cruise tick inside a compiled loop (per tick)",
    "adaptive-py": "Adaptive mode from Python, replaying a closed-loop run with noise (learning every tick)",
    "adaptive-loop": "Adaptive mode inside a compiled loop, the same replay (per tick)",
    "pred-qp": "Predictive nominal: the horizon QP (n=16, 17 rows + box), from Python; ours builds it too",
    "pred-tick-py": "Whole cruise tick with the predictive nominal, from Python",
    "pred-tick-loop": "Whole cruise tick with the predictive nominal inside a compiled loop (per tick)",
    "node-tick": "Inside the node: one timer callback (in-process, no transport)",
    "e2e": "End to end, publish on a timer: ego odometry sent -> cmd_vel from it received (2 processes, rclpy, Fast DDS loopback)",
    "e2e-ego": "End to end, publish on receipt of the ego odometry (2 processes, rclpy, Fast DDS loopback)",
}
ORDER = list(GROUP_TITLES)


def fmt(seconds: float) -> str:
    if seconds < 1e-6:
        return f"{seconds * 1e9:.1f} ns"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.2f} us"
    return f"{seconds * 1e3:.2f} ms"


def rows(data):
    out = {}
    for b in data["benchmarks"]:
        info = b.get("extra_info", {})
        raw = b["stats"].get("data")
        if not raw:
            raise SystemExit(f"{b['name']}: no raw data; run with --benchmark-save-data")
        per = float(info.get("per", 1))
        t = np.asarray(raw) / per  # pytest-benchmark stores per-iteration means already
        out.setdefault(b["group"], []).append(
            dict(name=info.get("what", b["name"]), median=float(np.median(t)), p99=float(np.percentile(t, 99)),
                 n=len(t), k=int(info.get("iterations", 1)), baseline=bool(info.get("baseline")),
                 misses=info.get("misses")))
    return out


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    acc_path = None
    if "--accuracy" in argv:
        i = argv.index("--accuracy")
        acc_path = argv[i + 1]
        del argv[i:i + 2]
    data = json.load(open(argv[0]))
    mi = data.get("machine_info", {})
    print(f"Run {data.get('datetime', '')}, CPU: {mi.get('cpu', {}).get('brand_raw', '?')}, "
          f"Python {mi.get('python_version', '?')}\n")
    groups = rows(data)
    for g in sorted(groups, key=lambda x: ORDER.index(x) if x in ORDER else 99):
        items = groups[g]
        base = next((r for r in items if r["baseline"]), None)
        print(f"### {GROUP_TITLES.get(g, g)}\n")
        print(f"| what | median | p99 | ratio to {base['name'] if base else '-'} | rounds x calls |")
        print("|---|---:|---:|---:|---:|")
        for r in sorted(items, key=lambda r: r["median"]):
            ratio = f"{r['median'] / base['median']:.3g}" if base else "-"
            extra = f" ({r['misses']} missed)" if r.get("misses") else ""
            print(f"| {r['name']}{extra} | {fmt(r['median'])} | {fmt(r['p99'])} | {ratio} | {r['n']} x {r['k']} |")
        print()
    if acc_path:
        acc = json.load(open(acc_path))
        print(f"### Accuracy, n=6, m=8 ({acc['instances']} random instances, worst over them)\n")
        print("| solver | largest row violation | largest distance to daqp's answer | distance to the core's answer | status not optimal |")
        print("|---|---:|---:|---:|---:|")
        for name, r in acc["solvers"].items():
            print(f"| {name} | {r['max_violation']:.2e} | {r['max_dist_daqp']:.2e} | {r['max_dist_core']:.2e} | {r['not_optimal']} |")
        print()


if __name__ == "__main__":
    main()
