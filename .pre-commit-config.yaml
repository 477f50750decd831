# `pre-commit install` once; then every commit runs ruff (lint + import order, configured in
# pyproject.toml) from the project's own environment, the same ruff `make test` runs.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check --fix
        entry: ruff check --fix
        language: system
        types: [python]
