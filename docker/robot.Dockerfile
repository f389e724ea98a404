# syntax=docker/dockerfile:1
# AtomVLA robot-side image: the ROS 2 Jazzy nodes (camera, streamer, subtask monitor, recorder,
# also the sim shim and a CPU policy) built with colcon, run as `ros2 run atomvla_ros <node>`.
# Build from the repository root:
#   docker build -f docker/robot.Dockerfile -t atomvla/robot:0.1.0 .
#
# ROS comes from the image's apt packages (/opt/ros/jazzy: rclpy, message packages, rmw_fastrtps,
# ros2 CLI, rosbag2), NOT from the PyPI ROS wheels the dev venv uses: the apt rclpy is built for
# this image's Python 3.12 and the `ros2` CLI needs it; a second rclpy from PyPI would shadow or
# clash with it. The non-ROS Python dependencies come from requirements/runtime.txt only (torch CPU,
# pin, ruckig, transformers, mcap, ...: what the robot's nodes need; no MuJoCo, no test or plot
# tools), into a venv that sees the system site-packages (the ROS docs' recipe for pip packages
# next to apt ROS). colcon (requirements/build.txt) is installed for the workspace build and
# uninstalled in the same layer.
ARG ROS_IMAGE=ros:jazzy-ros-base-noble
FROM ${ROS_IMAGE}

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    ATOMVLA_HOME=/opt/atomvla \
    ATOMVLA_VENV=/opt/atomvla/venv \
    ATOMVLA_WS=/opt/atomvla/src/ros2_ws \
    ROS_HOME=/tmp/ros_home \
    MUJOCO_GL=egl \
    HF_HUB_OFFLINE=1 \
    TRANSFORMERS_OFFLINE=1 \
    RMW_IMPLEMENTATION=rmw_fastrtps_cpp

# apt: the ROS packages the nodes use (in ros-base already; named so a slimmer base fails here,
# not at run time), the MCAP storage plugin for `ros2 bag`, venv support, EGL/OSMesa for MuJoCo.
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
       python3-venv \
       ros-jazzy-rclpy ros-jazzy-rmw-fastrtps-cpp ros-jazzy-ros2cli \
       ros-jazzy-std-msgs ros-jazzy-std-srvs ros-jazzy-sensor-msgs ros-jazzy-trajectory-msgs \
       ros-jazzy-diagnostic-msgs ros-jazzy-geometry-msgs ros-jazzy-rosbag2-storage-mcap \
       libegl1 libgl1 libosmesa6 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

# Non-root user; uid 1000 by default (the usual uid of the vendor SDK's account, so Fast DDS
# shared-memory files are readable both ways). Ubuntu 24.04 images ship a user `ubuntu` with
# that uid: remove it first.
ARG USER_UID=1000
ARG USER_GID=1000
RUN if id -u ubuntu >/dev/null 2>&1; then userdel --remove ubuntu; fi \
    && groupadd --gid "${USER_GID}" atomvla \
    && useradd --uid "${USER_UID}" --gid "${USER_GID}" --create-home --shell /bin/bash atomvla \
    && mkdir -p /data/recordings /weights "${ROS_HOME}" \
    && chown atomvla:atomvla /data/recordings "${ROS_HOME}"

# Python dependencies, pinned by requirements/runtime.txt; torch first and from the CPU index, so
# nothing pulls the multi-GB CUDA build onto the robot computer.
ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
ARG SETUPTOOLS_VERSION=79.0.1
COPY requirements ${ATOMVLA_HOME}/src/requirements
RUN python3 -m venv --system-site-packages "${ATOMVLA_VENV}" \
    && "${ATOMVLA_VENV}/bin/pip" install "setuptools==${SETUPTOOLS_VERSION}" \
    && "${ATOMVLA_VENV}/bin/pip" install --index-url "${TORCH_INDEX_URL}" "torch==${TORCH_VERSION}" \
    && "${ATOMVLA_VENV}/bin/pip" install -r "${ATOMVLA_HOME}/src/requirements/runtime.txt"

# The three packages and the colcon workspace (ros2_ws/src holds relative links to them).
COPY robot_description ${ATOMVLA_HOME}/src/robot_description
COPY atomvla_core ${ATOMVLA_HOME}/src/atomvla_core
COPY atomvla_ros ${ATOMVLA_HOME}/src/atomvla_ros
COPY ros2_ws/src ${ATOMVLA_WS}/src
# colcon from the venv, so the node executables get the venv's python in their #! line; it is a
# build tool, not part of the runtime: it and everything it brought are uninstalled in the same layer.
WORKDIR ${ATOMVLA_WS}
RUN "${ATOMVLA_VENV}/bin/pip" freeze --all | sort > /tmp/before.txt \
    && "${ATOMVLA_VENV}/bin/pip" install -r "${ATOMVLA_HOME}/src/requirements/build.txt" \
    && "${ATOMVLA_VENV}/bin/pip" freeze --all | sort > /tmp/after.txt \
    && . /opt/ros/jazzy/setup.bash \
    && PATH="${ATOMVLA_VENV}/bin:${PATH}" colcon build --event-handlers console_direct- \
    && rm -rf build log \
    && comm -13 /tmp/before.txt /tmp/after.txt > /tmp/build-only.txt \
    && "${ATOMVLA_VENV}/bin/pip" uninstall -y -r /tmp/build-only.txt \
    && rm /tmp/before.txt /tmp/after.txt /tmp/build-only.txt

COPY --chmod=0755 docker/entrypoint.sh docker/healthcheck.sh ${ATOMVLA_HOME}/bin/
COPY docker/fastdds_shm.xml /etc/atomvla/fastdds_shm.xml
ENV FASTRTPS_DEFAULT_PROFILES_FILE=/etc/atomvla/fastdds_shm.xml

USER ${USER_UID}:${USER_GID}
WORKDIR /home/atomvla
# Docker marks the container unhealthy when the node's /diagnostics status is missing,
# ERROR or STALE (atomvla_ros.tools.healthcheck).
HEALTHCHECK --interval=30s --timeout=20s --start-period=60s --retries=3 \
    CMD ["/opt/atomvla/bin/healthcheck.sh"]
ENTRYPOINT ["/opt/atomvla/bin/entrypoint.sh"]
CMD ["--help"]
