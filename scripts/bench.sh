#!/usr/bin/env bash
# `make bench`: every benchmark prints its measurement, its baseline (run in the same
# process) and the ratio against the goal. Benchmarks never fail the build on speed.
set -uo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
status=0
for script in benchmarks/bench_*.py; do
  echo
  echo "=== $script"
  if ! "$BIN/python" "$script"; then
    echo "!!! $script failed" >&2
    status=1
  fi
done
exit $status
