# The two commands of the README, and the pieces CI runs.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: setup demo test lint typecheck check docs figures

$(BIN)/wheelassist: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,plots]'
	touch $@

setup: $(BIN)/wheelassist

demo: setup
	$(BIN)/wheelassist sim

# The import contract (pyproject.toml [tool.importlinter], docs/architecture.md) and the rule
# tests of tests/lint (no import cycle, a stdlib-only core, no function over 100 lines).
lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports --no-cache --no-logo
	$(BIN)/pytest -q -p no:cacheprovider tests/lint

typecheck: setup
	$(BIN)/mypy

# The unit tier spread over the cores, then the integration and system tiers in one process
# (their real-time and UML tests judge timing: they do not compete with each other).
test: setup lint typecheck
	bash tests/uml/ensure-uml.sh
	$(BIN)/pytest -q -n auto -m "not integration and not system"
	$(BIN)/pytest -q --durations=15 -m "(integration or system) and not soak"

# The fast tier: lint, types and the unit tests of every package (no integration, system or UML tests).
check: setup lint typecheck
	$(BIN)/pytest -q -n auto -m "not integration and not system"

# Every generated document (docs/faults.md, docs/fault-matrix.md, the blocks of docs/safety.md,
# config/default.yaml): runs the fault-injection matrix and the short soak, minutes.
docs: setup
	$(BIN)/python -m daemon.tools.docs

# The figures of docs/remark1.md (the controller's functions per preset) into docs/img; they
# need matplotlib (the plots extra, in the dev venv). Seconds.
figures: setup
	$(BIN)/wheelassist figures --out docs/img
