#!/usr/bin/env bash
# Run every benchmark (they print medians and ratios; none asserts). Usage: make bench
#   bash scripts/bench.sh --quick   every benchmark's --quick smoke run (small sizes, few repeats)
# A crashing benchmark does not stop the others, but makes the run fail (listed at the end).
set -euo pipefail
cd "$(dirname "$0")/.."
args=()
for a in "$@"; do
  case "$a" in
    --quick) args+=(--quick) ;;
    *) echo "usage: bash scripts/bench.sh [--quick]" >&2; exit 2 ;;
  esac
done
. scripts/ros_env.sh
failed=()
for b in benchmarks/*.py; do
  echo "=== $b${args[*]+ ${args[*]}}"
  rc=0
  loopback_only .venv/bin/python "$b" ${args[@]+"${args[@]}"} || rc=$?
  if [ "$rc" -ne 0 ]; then
    echo "[bench] $b failed (rc=$rc)" >&2
    failed+=("$b")
  fi
done
if [ "${#failed[@]}" -gt 0 ]; then
  echo "[bench] ${#failed[@]} benchmark(s) failed: ${failed[*]}" >&2
  exit 1
fi
