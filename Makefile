# Two commands on a fresh machine with Python 3.11+ and PyPI:
#   make demo   create .venv, install, run the most complete pipeline on small defaults
#   make test   create .venv, install with test extras, run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: demo test bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[dev]'
	touch $@

DEMO := demo-output

demo: $(VENV)/.installed
	$(BIN)/ftcollect sim-check --seconds 10
	rm -rf $(DEMO)
	$(BIN)/ftcollect fsds --ik-class 1 --duration 3m --episode 60s --seed 0 --workers 2 --out $(DEMO)/logs
	$(BIN)/ftcollect info $(DEMO)/logs/fsds_ik1_s0_e0000.mcap
	$(BIN)/ftcollect convert $(DEMO)/logs --name demo --version 0.1.0 --out $(DEMO)/registry
	$(BIN)/ftcollect datasets verify $(DEMO)/registry/demo/0.1.0

test: $(VENV)/.installed
	$(BIN)/python -m pytest

bench: $(VENV)/.installed
	$(BIN)/python benchmarks/bench_sim.py

clean:
	rm -rf $(VENV) build dist .pytest_cache $(DEMO)
