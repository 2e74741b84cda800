# For those who use pre-commit (`pre-commit install`): the same checks as `make lint`, with the
# tools of the project's .venv (make creates it), so hooks and CI run the same versions and
# check the same paths (the Makefile's LINT_PATHS, the files of pyproject.toml's [tool.mypy]).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check and ruff format --check (make lint-ruff)
        entry: make lint-ruff
        language: system
        types: [python]
        pass_filenames: false
      - id: mypy
        name: mypy (make lint-types)
        entry: make lint-types
        language: system
        types: [python]
        pass_filenames: false
