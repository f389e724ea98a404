# Defaults of atomvla_ros.sim_robot_node (the MuJoCo hardware shim). The node declares every
# parameter below with these values; override with --ros-args -p key:=value or --params-file.
sim_robot_node:
  ros__parameters:
    # Episode: a task of atomvla_core.sim.TASKS, its seed, a perturbation of PERTURBATIONS
    # (none | position | distractor | height | paraphrase | all). Changing one at run time
    # takes effect at the next /sim/reset (std_srvs/Trigger).
    task: cube_to_bowl
    seed: 0
    perturbation: none
    # Wall-clock pacing: sim seconds per wall second (1.0 = real time; < 1 slower, > 1 faster).
    real_time_factor: 1.0
    # Sim time: publish /clock (rosgraph_msgs/Clock) from the physics and stamp everything with
    # it, for nodes started with use_sim_time:=true (`atomvla run sim` / `eval ros` do that by
    # default). A machine that cannot keep real time then slows the world for the whole stack;
    # on wall time the nodes' timestamps run ahead of a lagging physics instead. The clock starts
    # at the wall time of start-up, only goes forward (also across /sim/reset), and ticks every
    # 1/clock_rate_hz s of sim time (must divide the 500 Hz physics; 100 = the control rate).
    publish_clock: false
    clock_rate_hz: 100.0
    # Joint feedback (/hdas/feedback_*), in sim time. The vendor publishes at > 400 Hz.
    feedback_rate_hz: 400.0
    # Ground truth (/sim/object_poses, /sim/task_success), in sim time.
    ground_truth_rate_hz: 20.0
    # Joint tracker: target slew limit as a multiple of joint_limits.yaml max_velocity (0 = off).
    tracker_velocity_scale: 1.0
    # Cameras: JPEG CompressedImage on the vendor topics; rate 0 switches a camera off.
    # The real head camera streams 1280x720, the D405 wrist cameras 640x360 (paper). The head
    # default is 640x360 because a CPU renderer does 1280x720 at only ~12 fps (benchmarks/sim.py);
    # set cameras.head.width:=1280 cameras.head.height:=720 where a GPU renders.
    cameras:
      head: {width: 640, height: 360, rate_hz: 15.0}
      wrist_left: {width: 640, height: 360, rate_hz: 15.0}
      wrist_right: {width: 640, height: 360, rate_hz: 15.0}
    jpeg_quality: 85
    # Rendering quality switches (each costs several x on a CPU renderer).
    shadows: false
    antialias: false
    # /diagnostics period and the throttle of warnings about rejected commands (per topic+reason).
    diagnostics_period_s: 1.0
    warn_throttle_s: 1.0
