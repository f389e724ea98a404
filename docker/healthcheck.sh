#!/usr/bin/env bash
# HEALTHCHECK of the AtomVLA images: exit 0 when the container's node reports OK/WARN on
# /diagnostics, 1 when its status is missing, ERROR or STALE (atomvla_ros.tools.healthcheck).
# The node is ATOMVLA_NODE if set, else the one the entry point recorded at start.
# A container that runs no node (atomvla bag play, torchrun, a shell) has nothing to check: 0.
# ATOMVLA_HEALTHCHECK_TIMEOUT (s, default 10) bounds the wait for the node's first status.
set -eo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
state_dir="${ATOMVLA_STATE_DIR:-/tmp/atomvla}"
node="${ATOMVLA_NODE:-}"
if [ -z "${node}" ] && [ -f "${state_dir}/node" ]; then
  node="$(head -n 1 "${state_dir}/node")"
fi
if [ -z "${node}" ]; then
  echo "healthy: this container runs no atomvla_ros node; nothing to check"
  exit 0
fi
# The entry point sets up ROS the same way as for the node itself (same domain, discovery, profile).
exec "${here}/entrypoint.sh" python -m atomvla_ros.tools.healthcheck "${node}" \
  --timeout "${ATOMVLA_HEALTHCHECK_TIMEOUT:-10}" --settle 1
