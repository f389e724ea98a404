# The checks `make lint` and CI run, before every commit: `.venv/bin/pre-commit install` once (README).
# Local hooks on the venv's pinned tools (requirements/dev.txt), so pre-commit, `make lint` and CI run the same
# versions with the same pyproject.toml, and nothing is fetched from outside the package registry.
default_install_hook_types: [pre-commit]
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: mypy
        name: mypy
        # the whole configured tree (pyproject.toml [tool.mypy] files), incremental through .mypy_cache
        entry: .venv/bin/mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false
        require_serial: true
