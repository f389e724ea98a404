# Defaults of atomvla_ros.streamer_node: /atomvla/action_chunk -> Ruckig -> the vendor command topics.
# Every key is a declared ROS parameter; override with --ros-args -p key:=value or --params-file.
# Limits (position, velocity, acceleration, jerk) come from robot_description/config/joint_limits.yaml.
#
# Interface
#   subscribes  /atomvla/action_chunk                      trajectory_msgs/JointTrajectory (14 joints)
#               /hdas/feedback_arm_{left,right}            sensor_msgs/JointState (position[:6])
#               /hdas/feedback_gripper_{left,right}        sensor_msgs/JointState (position[0], 0..100)
#               /atomvla/estop                             std_msgs/Bool (True latches the e-stop;
#                                                          False does not release it)
#   publishes   /motion_target/target_joint_state_arm_{left,right}      JointState position[6]
#               /motion_target/target_position_gripper_{left,right}     JointState position[g]
#               /diagnostics                               state, rejections by reason, cycle timing
#   service     reset_service (std_srvs/Trigger)           releases an e-stop or tracking fault once
#                                                          the command has stopped; then holds
#               ~/enable (std_srvs/SetBool)                false: publish nothing (answers the final status,
#                                                          JSON); true: fresh streamer from new feedback
#                                                          (episode resets, `atomvla eval ros`)
streamer_node:
  ros__parameters:
    # Shadow mode: publish the commands under /atomvla/shadow/<vendor topic> instead, and nothing
    # on the vendor command topics (watch what the policy would do before it moves the robot).
    shadow: false
    # Control loop: one command per cycle on every vendor command topic.
    control_rate_hz: 100.0
    # Real-time scheduling of this process on the robot computer (docker/README.md, "Real-time
    # settings"): SCHED_FIFO priority 1-99 (0 = normal scheduling) and the CPUs to pin it to
    # ("3", "2-3"; "any" = no pinning). A refusal (no CAP_SYS_NICE / rtprio limit) is logged
    # and shown on /diagnostics ("scheduling"); the node then runs as a normal process.
    realtime_priority: 0
    cpu_affinity: any
    # The arm follows a smooth reference through each chunk (a least-squares cubic with velocity
    # and acceleration); Ruckig catches up to the reference's state this far ahead (s), due then.
    lookahead: 0.15
    # A chunk's end is not a stop: past its last step the arm's end velocity fades to rest over
    # coast (s; 0 = stop on the last step). A new chunk takes over from the previous reference
    # through a C2 blend over blend (s; 0 = switch at once).
    coast: 0.2
    blend: 0.2
    # No valid chunk covering the present for this long (s, after the newest chunk's last step):
    # jerk-limited stop, then hold (stopped_by_watchdog) until the next chunk.
    chunk_timeout: 0.2
    # Grippers snap to open (>= threshold) or closed; < 0 keeps the policy's continuous values.
    gripper_binarize_threshold: -1.0
    # Safety envelope. Commands stay position_margin (rad) inside the arm joint limits and
    # gripper_margin (units) inside 0..100; limit_scale (0, 1] scales the velocity, acceleration
    # and jerk limits for normal motion (the e-stop always brakes with the full limits).
    position_margin: 0.05
    gripper_margin: 0.0
    limit_scale: 1.0
    # A chunk is refused as a whole when its target for now is more than max_jump (rad, arm) from
    # the current command, when a step needs more than max_step_velocity_factor x max_velocity
    # (arm), or when its stamp is more than max_future (s) ahead of this node's clock.
    max_jump: 0.35
    max_step_velocity_factor: 2.0
    max_future: 0.5
    # Tracking guard: |feedback - command| above the threshold (rad, arm joints) for this many
    # consecutive cycles -> controlled stop, latched (tracking_fault). threshold <= 0 disables it.
    # Sized from measured tracking (benchmarks/tracking_guard.py, sim, held-out seeds 1000-1009):
    # the largest error held for 10 cycles in healthy runs was 0.020 rad (expert, 0.05 s latency),
    # 0.025 (expert, 0.15 s) and 0.031 (demo checkpoint, 0.1 s), i.e. 0.25 leaves 8x headroom;
    # single-cycle peaks (contacts, chunk switches) reached 0.15 rad in 50 `eval sim` episodes and
    # 0.25 through the ROS graph, which the 10-cycle window rides out. On the robot, measure the
    # vendor controller's lag on a recorded run before lowering it.
    tracking_error_threshold: 0.25
    tracking_error_cycles: 10
    # Feedback older than this (s) is not used by the tracking guard (reported on /diagnostics).
    feedback_timeout: 0.1
    # "" = robot_description/config/joint_limits.yaml
    joint_limits_path: ""
    reset_service: /atomvla/streamer/reset_estop
    diagnostics_period_s: 1.0
    # At most one warning per reason per this many seconds (rejected chunks, bad feedback).
    warn_throttle_s: 1.0
