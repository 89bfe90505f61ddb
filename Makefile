# circform: two commands do everything on a fresh machine.
#   make run   create .venv if needed, install circform, run the paper's experiments into out/paper/
#   make test  install the test extras into the same .venv and run the whole suite
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
EXTRAS ?= test,sweep,ros,physics
STAMP := $(VENV)/.installed-$(EXTRAS)

.PHONY: run test lint format bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed-base: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $@

run: $(VENV)/.installed-base
	$(BIN)/circform paper --out out/paper

test: $(STAMP)
	$(BIN)/python -m pytest -m "not benchmark" -q

lint: $(STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench

format: $(STAMP)
	$(BIN)/ruff format src tests bench
	$(BIN)/ruff check --fix src tests bench

bench: $(STAMP)
	$(BIN)/python bench/run.py --quick

clean:
	rm -rf $(VENV) out .pytest_cache
