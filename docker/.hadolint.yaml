# hadolint settings for docker/*.Dockerfile (tests/unit/test_docker_images.py runs hadolint with it).
ignored:
  # Pin apt package versions: the ROS apt repository keeps only the newest build of each package
  # and Ubuntu's updates pocket moves on too, so an `=version` pin breaks the build within weeks.
  # Reproducibility comes from the pinned base image tags and the pinned requirements/*.txt instead.
  - DL3008
