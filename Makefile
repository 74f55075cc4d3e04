# Set-up and entry points. `make demo` and `make test` work on a fresh clone:
# they create .venv, install everything (torch pinned to the CPU build through
# constraints.txt) and then run.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: venv demo test test-fast lint format bench bench-sim claims clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

demo: venv
	$(VENV)/bin/vaisdc-mj report --out results/report

test: venv lint
	$(PY) -m pytest -q

test-fast: venv
	$(PY) -m pytest -q -m "not slow"

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: venv
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: venv
	$(VENV)/bin/vaisdc-mj bench mpc --out results/bench/mpc.json

bench-sim: venv
	$(VENV)/bin/vaisdc-mj bench sim --out results/bench/sim.json

claims: venv
	$(VENV)/bin/vaisdc-mj claims --out results/claims

clean:
	rm -rf results .pytest_cache .ruff_cache
