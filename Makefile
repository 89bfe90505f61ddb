# circform: two commands do everything on a fresh machine.
#   make run   create .venv if needed, install circform, run the paper's experiments into out/paper/
#   make test  install the test extras into the same .venv and run the whole suite
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
EXTRAS ?= test,sweep,ros,video,foxglove,physics
STAMP := $(VENV)/.installed-$(EXTRAS)

.PHONY: run test lint format bench clean browser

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

test: $(STAMP) browser
	$(BIN)/python -m pytest -m "not benchmark" -q

# Headless Chromium for the HTML report's browser test (Debian's package; needs root and apt).
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-headless-shell >/dev/null 2>&1 || \
	  (export DEBIAN_FRONTEND=noninteractive; apt-get install -y -qq chromium >/dev/null 2>&1 || \
	   (apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq chromium >/dev/null 2>&1)) || \
	  echo "make: no headless Chromium could be installed; the report's browser tests will skip"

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
