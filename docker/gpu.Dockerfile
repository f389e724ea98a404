# syntax=docker/dockerfile:1
# AtomVLA GPU-host image: CUDA PyTorch + the project, for policy_node (the 4B policy) and for
# training with torchrun. Build from the repository root:
#   docker build -f docker/gpu.Dockerfile -t atomvla/gpu:0.1.0 .
#
# The project is installed the README way (scripts/setup.sh): a venv, torch first, then the
# pinned requirements/train.txt (runtime + sim + training) and requirements/ros-pypi.txt (ROS 2
# Jazzy from the PyPI wheels: ros-jazzy-rclpy, messages), then the three packages editable; no
# test or lint tools (requirements/dev.txt). There is no /opt/ros in this image, so there is only one rclpy;
# there is also no `ros2` CLI, so nodes run as `python -m atomvla_ros.<node>`.
# torch comes from PyPI, whose Linux x86-64 wheel is the CUDA build and brings its CUDA libraries
# as pip packages; the base image only needs to match the host driver (README: GPU host).
ARG CUDA_IMAGE=nvidia/cuda:12.8.1-base-ubuntu24.04
FROM ${CUDA_IMAGE}

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    ATOMVLA_HOME=/opt/atomvla \
    ATOMVLA_VENV=/opt/atomvla/venv \
    ROS_HOME=/tmp/ros_home \
    MUJOCO_GL=egl \
    HF_HUB_OFFLINE=1 \
    TRANSFORMERS_OFFLINE=1 \
    RMW_IMPLEMENTATION=rmw_fastrtps_cpp \
    NVIDIA_DRIVER_CAPABILITIES=compute,utility,graphics

RUN apt-get update \
    && apt-get install -y --no-install-recommends \
       python3 python3-venv ca-certificates libegl1 libgl1 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

ARG USER_UID=1000
ARG USER_GID=1000
RUN if id -u ubuntu >/dev/null 2>&1; then userdel --remove ubuntu; fi \
    && groupadd --gid "${USER_GID}" atomvla \
    && useradd --uid "${USER_UID}" --gid "${USER_GID}" --create-home --shell /bin/bash atomvla \
    && mkdir -p /weights /data /out "${ROS_HOME}" \
    && chown atomvla:atomvla /out "${ROS_HOME}"

ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX_URL=https://pypi.org/simple
ARG SETUPTOOLS_VERSION=79.0.1
COPY requirements ${ATOMVLA_HOME}/src/requirements
RUN python3 -m venv "${ATOMVLA_VENV}" \
    && "${ATOMVLA_VENV}/bin/pip" install "setuptools==${SETUPTOOLS_VERSION}" \
    && "${ATOMVLA_VENV}/bin/pip" install --index-url "${TORCH_INDEX_URL}" "torch==${TORCH_VERSION}" \
    && "${ATOMVLA_VENV}/bin/pip" install -r "${ATOMVLA_HOME}/src/requirements/train.txt" \
       -r "${ATOMVLA_HOME}/src/requirements/ros-pypi.txt"

COPY robot_description ${ATOMVLA_HOME}/src/robot_description
COPY atomvla_core ${ATOMVLA_HOME}/src/atomvla_core
COPY atomvla_ros ${ATOMVLA_HOME}/src/atomvla_ros
WORKDIR ${ATOMVLA_HOME}/src
RUN "${ATOMVLA_VENV}/bin/pip" install --no-deps --no-build-isolation \
      -e ./robot_description -e ./atomvla_core -e ./atomvla_ros

COPY --chmod=0755 docker/entrypoint.sh docker/healthcheck.sh ${ATOMVLA_HOME}/bin/
COPY docker/fastdds_shm.xml /etc/atomvla/fastdds_shm.xml
ENV PATH=${ATOMVLA_VENV}/bin:${PATH} \
    FASTRTPS_DEFAULT_PROFILES_FILE=/etc/atomvla/fastdds_shm.xml

USER ${USER_UID}:${USER_GID}
WORKDIR /home/atomvla
HEALTHCHECK --interval=30s --timeout=20s --start-period=120s --retries=3 \
    CMD ["/opt/atomvla/bin/healthcheck.sh"]
ENTRYPOINT ["/opt/atomvla/bin/entrypoint.sh"]
CMD ["--help"]
