# The same checks as `make lint`, with the ruff of the project's venv (`make setup`):
# local hooks, `language: system`, so pre-commit needs no network and no hook repositories.
#   pip install pre-commit && pre-commit install      # then every `git commit` runs them
#   pre-commit run --all-files                        # check the whole tree now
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
