# The two commands of the README: `make run` (console on the simulator) and `make test`.
# Each creates or refreshes .venv from pyproject.toml first; nothing else is needed.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# pytest workers of `make test` (pytest-xdist); the `serial` tests run alone after them
TEST_WORKERS ?= 2
STAMP := $(VENV)/.installed
# one BLAS thread, as `retrace` runs (server/cli.py: small products, oversubscribed cores)
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: run test lint typecheck venv bench eval clean

$(STAMP): pyproject.toml
	@$(PYTHON) scripts/check_python.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/retrace serve --sim

lint: $(STAMP)
	$(BIN)/ruff check core server tests scripts
	$(BIN)/lint-imports

typecheck: $(STAMP)
	$(BIN)/mypy core server

test: $(STAMP)
	@bash scripts/ensure-chromium.sh
	$(BIN)/ruff check core server tests scripts
	$(BIN)/lint-imports
	$(BIN)/mypy core server
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile -m 'not serial'
	$(BIN)/python -m pytest -m serial

bench: $(STAMP)
	$(BIN)/retrace bench

eval: $(STAMP)
	$(BIN)/retrace eval --out out/eval

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
