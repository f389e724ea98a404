#!/usr/bin/env bash
# The test suite, as `make test` runs it: in parallel (pytest-xdist, ATOMVLA_TEST_WORKERS processes,
# default 3; 0 runs in this process), each worker in its own ROS domain (tests/conftest.py), one
# test file per worker at a time (its module fixtures are built once). Extra arguments go to pytest:
#   bash scripts/run_tests.sh -k streamer -x        ATOMVLA_TEST_WORKERS=0 bash scripts/run_tests.sh --pdb
# CI=1 (set by .ci/run) selects hypothesis' derandomised `ci` profile: the same draws every run.
# Tests marked `realtime` (wall-clock rates and deadlines of a live ROS graph) run afterwards, one at
# a time: beside three other workers on 2 cores they measure the neighbours, not the code. With
# your own -m (e.g. -m ros) one phase runs what it selects.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/ros_env.sh
workers=${ATOMVLA_TEST_WORKERS:-3}
xdist=()
if [ "$workers" != 0 ]; then xdist=(-n "$workers" --dist loadfile); fi
echo "[test] ROS_DOMAIN_ID=$ROS_DOMAIN_ID (+ worker index), loopback only, ${workers} worker(s)"
user_marks=0
for a in "$@"; do case "$a" in -m|-m*) user_marks=1 ;; esac; done
if [ "$workers" = 0 ] || [ "$user_marks" = 1 ]; then  # one phase: the caller's own -m selects
  loopback_only .venv/bin/python -m pytest ${xdist[@]+"${xdist[@]}"} "$@"
  exit
fi
rc=0
loopback_only .venv/bin/python -m pytest "${xdist[@]}" -m "not realtime" "$@" || rc=$?
for a in "$@"; do case "$a" in -x|--exitfirst) [ "$rc" != 0 ] && [ "$rc" != 5 ] && exit "$rc" ;; esac; done
echo "[test] the realtime tests, alone"
rc2=0
loopback_only .venv/bin/python -m pytest -m realtime "$@" || rc2=$?
[ "$rc2" = 5 ] && rc2=0  # none selected (e.g. by -k)
[ "$rc" = 5 ] && rc=0
[ "$rc" != 0 ] && exit "$rc"
exit "$rc2"
