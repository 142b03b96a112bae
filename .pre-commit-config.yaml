# pre-commit hooks (pip install pre-commit; pre-commit install): the same checks as
# `make lint` and `make typecheck`, with the tools of the project's virtualenv
# (make venv installs them through the test extra).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (make lint)
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (make typecheck)
        entry: make typecheck
        language: system
        types: [python]
        pass_filenames: false
