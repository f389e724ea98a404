# make demo : set up (first time), then run the full stack in simulation
# make test : set up (first time), then run the test suite
# make lint : ruff check, ruff format --check, mypy (pyproject.toml); make format: rewrite the formatting
# The venv is rebuilt only when one of SETUP_INPUTS changed (.venv/.stamp).
SETUP_INPUTS := $(wildcard requirements/*.txt) scripts/setup.sh scripts/setup_libero.sh atomvla_core/setup.py atomvla_ros/setup.py robot_description/setup.py
STAMP := .venv/.stamp

.PHONY: setup test lint format demo bench colcon clean libero lerobot-venv
setup: $(STAMP)
$(STAMP): $(SETUP_INPUTS)
	bash scripts/setup.sh

test: setup
	bash scripts/run_tests.sh

lint: setup
	bash scripts/lint.sh

# the formatter, then ruff's safe autofixes (unused imports, ...); what is left `make lint` reports
format: setup
	.venv/bin/ruff format .
	.venv/bin/ruff check --fix-only .

# LIBERO's interpreter alone (.venv/libero; make setup builds it too)
libero:
	bash scripts/setup_libero.sh

# LeRobot's interpreter (.venv/lerobot, ~8 GB; not part of setup): the study's peer row R0 (configs/study.yaml)
lerobot-venv:
	bash scripts/setup_lerobot.sh

demo: setup
	bash scripts/demo.sh

bench: setup
	bash scripts/bench.sh

colcon: setup
	bash scripts/colcon_build.sh

clean:
	rm -rf .venv ros2_ws/build ros2_ws/install ros2_ws/log
