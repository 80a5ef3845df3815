# The two commands of the README, and the pieces CI runs.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test lint typecheck

$(BIN)/wheelassist: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,plots]'
	touch $@

setup: $(BIN)/wheelassist

demo: setup
	$(BIN)/wheelassist sim

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: setup
	$(BIN)/mypy

test: setup lint typecheck
	bash tests/uml/ensure-uml.sh
	$(BIN)/pytest -q
