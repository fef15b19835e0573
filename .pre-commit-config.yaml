# The same ruff as CI (pyproject's dev extra pins it): lint with fixes, then format.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8
    hooks:
      - id: ruff
        args: [--fix]
      - id: ruff-format
