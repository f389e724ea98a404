# Sourced by the test/demo scripts: ROS on loopback, in this run's own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}
export MUJOCO_GL=${MUJOCO_GL:-egl}
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
export PYTHONUNBUFFERED=1
# As root, run in a private network namespace that has only loopback: DDS cannot leave the host.
# Usage: loopback_only CMD ARGS...
loopback_only() {
  if [ "$(id -u)" -eq 0 ] && [ -z "${ATOMVLA_NO_NETNS:-}" ] && unshare -n true 2>/dev/null; then
    ATOMVLA_IN_NETNS=1 unshare -n sh -c 'ip link set lo up && exec "$@"' sh "$@"
  else
    "$@"
  fi
}
