# Three commands on a fresh machine: `make run`, `make test` and `make lint`.
# Each (re)creates the local .venv from pyproject.toml when that file changes.
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed
LINT_STAMP := $(VENV)/.installed-lint

# What ruff checks (all the rules in pyproject.toml) and `ruff format --check` covers: the whole tree.
LINT_PATHS := .

.PHONY: run test lint lint-ruff lint-types bench clean

$(STAMP): pyproject.toml
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	@# MAVProxy for tests/test_signing_mavproxy.py, without the GUI packages it declares (pyproject.toml)
	$(VENV)/bin/python -m pip install --quiet --no-deps 'mavproxy>=1.8.75'
	@touch $(STAMP)

$(LINT_STAMP): $(STAMP)
	$(VENV)/bin/python -m pip install --quiet -e '.[test,lint]'
	@touch $(LINT_STAMP)

run: $(STAMP)
	$(VENV)/bin/sitl run $(ARGS)

# `sitl compile` first: a machine's first compile of the hot path happens once, not in every worker
test: $(STAMP)
	$(VENV)/bin/sitl compile
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

# ruff (lint and format) and mypy (the files and strictness in pyproject.toml's [tool.mypy]).
lint: lint-ruff lint-types

lint-ruff: $(LINT_STAMP)
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/ruff format --check $(LINT_PATHS)

lint-types: $(LINT_STAMP)
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(VENV)/bin/sitl bench physics

clean:
	rm -rf $(VENV) build dist *.egg-info .mypy_cache .ruff_cache
