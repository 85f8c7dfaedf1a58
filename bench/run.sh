#!/usr/bin/env bash
# Latency benchmarks pinned to two CPUs. Writes bench/results/<stamp>.json (pytest-benchmark, raw
# timings included), bench/results/accuracy.json, bench/results/compiled.md (compiled-code
# projection vs daqp's C time), bench/results/iterations.md (iterations of a cold solve)
# and bench/results/<stamp>.md (the table), and copies the table to
# latest.md. Only the markdown is kept in git (.gitignore: bench/results/*.json).
# Usage: bench/run.sh [extra pytest args, e.g. -k core]
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
ROOT="$(dirname "$HERE")"
PY="${PYTHON:-python}"
CPUS="${BENCH_CPUS:-0,1}"
OUT="$HERE/results"
mkdir -p "$OUT"
STAMP="$(date +%Y%m%d-%H%M%S)"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   # no DDS traffic leaves loopback
export ROS_DOMAIN_ID=171                         # private; each e2e config also picks its own (171..176)
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export PYTHONWARNINGS=ignore
cd "$ROOT"
taskset -c "$CPUS" "$PY" -m pytest "$HERE" -o python_files='bench_*.py' -o testpaths=bench -p no:cacheprovider \
  -q --benchmark-only --benchmark-save-data --benchmark-json="$OUT/$STAMP.json" \
  --benchmark-columns=median,mean,max,rounds --benchmark-sort=name -W ignore "$@"
taskset -c "$CPUS" "$PY" "$HERE/accuracy.py" "$OUT/accuracy.json" 300 >/dev/null
(cd "$HERE" && taskset -c "$CPUS" "$PY" compiled.py "$OUT/compiled.md" >/dev/null)
(cd "$HERE" && taskset -c "$CPUS" "$PY" iterations.py "$OUT/iterations.md" >/dev/null)
{ "$PY" "$HERE/report.py" "$OUT/$STAMP.json" --accuracy "$OUT/accuracy.json"; echo; cat "$OUT/compiled.md";
  echo; cat "$OUT/iterations.md"; } | tee "$OUT/$STAMP.md"
cp "$OUT/$STAMP.json" "$OUT/latest.json"
cp "$OUT/$STAMP.md" "$OUT/latest.md"
echo "wrote $OUT/$STAMP.json and $OUT/$STAMP.md" >&2
