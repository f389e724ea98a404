#!/usr/bin/env bash
# The static checks, as `make lint`, .ci/run and pre-commit run them: lint, format check, types.
# Configuration in pyproject.toml. Rewrite the formatting with `make format`.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
start=$(date +%s)
"$BIN/ruff" check .
"$BIN/ruff" format --check .
"$BIN/mypy"
echo "[lint] ruff check, ruff format --check and mypy passed in $(( $(date +%s) - start )) s"
