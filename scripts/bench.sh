#!/usr/bin/env bash
# `make bench`: every benchmark prints its measurement, its baseline (run in the same
# process) and the ratio against the goal. Benchmarks never fail the build on speed.
# The runtime, localisation and peer benchmarks use export/*.onnx when `make demo` (or
# `dvc repro export`) made them. The real-photo training benchmark is separate and long:
#   make bench-real DATASET=path/to/yolo-or-voc-folder
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
status=0
for script in bench_ingest bench_labels bench_synth bench_runtime bench_localize \
              bench_geometry bench_hazards bench_ride bench_peer; do
  echo
  echo "=== benchmarks/$script.py"
  args=()
  # the arguments README.md and docs/ride.md name; writes eval/bench-ride.json
  [ "$script" = bench_ride ] && args=(--frames 30)
  if ! "$BIN/python" "benchmarks/$script.py" "${args[@]}"; then
    echo "!!! benchmarks/$script.py failed" >&2
    status=1
  fi
done
exit $status
