# AtomVLA deployment: robot-side nodes on the R1 Lite's computer (profile `robot`) and the policy
# on a GPU host (profile `gpu`). Every variable below is described in docker/README.md.
#   robot computer:  docker compose -f docker/compose.yaml --profile robot up -d
#   GPU host:        docker compose -f docker/compose.yaml --profile gpu up -d
# Host networking + host IPC/PID: DDS discovery and Fast DDS shared memory must work between
# these containers and the vendor SDK's nodes running directly on the robot computer.
name: atomvla

x-ros-environment: &ros-environment
  ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
  ROS_AUTOMATIC_DISCOVERY_RANGE: ${ROS_AUTOMATIC_DISCOVERY_RANGE:-SUBNET}
  ROS_STATIC_PEERS: ${ROS_STATIC_PEERS:-}
  FASTRTPS_DEFAULT_PROFILES_FILE: /etc/atomvla/fastdds_shm.xml

x-ros-service: &ros-service
  network_mode: host
  ipc: host
  pid: host
  user: "${ATOMVLA_UID:-1000}:${ATOMVLA_GID:-1000}"
  restart: unless-stopped
  # The nodes shut down cleanly on SIGINT (Ctrl-C); the recorder closes its MCAP file.
  stop_signal: SIGINT
  stop_grace_period: 15s
  environment: *ros-environment

x-robot-service: &robot-service
  <<: *ros-service
  image: ${ATOMVLA_ROBOT_IMAGE:-atomvla/robot:0.1.0}
  build:
    context: ..
    dockerfile: docker/robot.Dockerfile
  profiles: [robot]
  volumes:
    - ${ATOMVLA_FASTDDS_PROFILE:-./fastdds_shm.xml}:/etc/atomvla/fastdds_shm.xml:ro

services:
  camera_node:
    <<: *robot-service
    # frames at the checkpoint's input size (its config's image_size; qwen3vl-4b: 224x224)
    command: ["camera_node", "--ros-args",
              "-p", "width:=${ATOMVLA_CAMERA_WIDTH:-224}", "-p", "height:=${ATOMVLA_CAMERA_HEIGHT:-224}"]

  streamer_node:
    <<: *robot-service
    # SCHED_FIFO on a core of its own (docker/README.md, "Real-time settings"): the rights here,
    # the request in the parameters (realtime_priority 0 = normal scheduling, cpu_affinity any = no pinning)
    cap_add: [SYS_NICE]
    ulimits:
      rtprio: 99
    command: ["streamer_node", "--ros-args",
              "-p", "realtime_priority:=${ATOMVLA_STREAMER_RT_PRIORITY:-0}",
              "-p", "cpu_affinity:=${ATOMVLA_STREAMER_CPUS:-any}"]

  subtask_monitor_node:
    <<: *robot-service
    command: ["subtask_monitor_node"]

  recorder_node:
    <<: *robot-service
    command: ["recorder_node", "--ros-args", "-p", "out_dir:=/data/recordings"]
    volumes:
      - ${ATOMVLA_FASTDDS_PROFILE:-./fastdds_shm.xml}:/etc/atomvla/fastdds_shm.xml:ro
      - ${ATOMVLA_RECORD_DIR:-~/atomvla/recordings}:/data/recordings

  policy_node:
    <<: *ros-service
    image: ${ATOMVLA_GPU_IMAGE:-atomvla/gpu:0.1.0}
    build:
      context: ..
      dockerfile: docker/gpu.Dockerfile
    profiles: [gpu]
    command: ["policy_node", "--ros-args", "-p", "checkpoint:=/weights/policy", "-p", "device:=cuda", "-p", "dtype:=bfloat16"]
    volumes:
      - ${ATOMVLA_FASTDDS_PROFILE:-./fastdds_shm.xml}:/etc/atomvla/fastdds_shm.xml:ro
      # the checkpoint directory (config.json, model.safetensors, normalisation stats), read-only
      - ${ATOMVLA_CHECKPOINT_DIR:-~/atomvla/checkpoints/atomvla}:/weights/policy:ro
    healthcheck:
      start_period: 300s  # loading a 4B checkpoint onto the GPU takes minutes
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              device_ids: ["${ATOMVLA_GPU_ID:-0}"]
              capabilities: [gpu]
