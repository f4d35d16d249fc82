# Two commands on a fresh machine with Python 3.11+ and PyPI:
#   make demo   create .venv, install, run the most complete pipeline on small defaults
#   make test   create .venv, install with test extras, run the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: demo test bench paper clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet --disable-pip-version-check torch==2.13.0
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[dev,train,onnx,serial,ros2,live,ray]'
	touch $@

DEMO := demo-output

demo: $(VENV)/.installed
	$(BIN)/ftcollect sim-check --seconds 10
	rm -rf $(DEMO)
	$(BIN)/ftcollect fsds --ik-class 1 --duration 5m --episode 20s --seed 0 --workers 2 --out $(DEMO)/logs
	$(BIN)/ftcollect csds --ik-class 1 --duration 2m --episode 40s --hold 10s --seed 0 --workers 2 --out $(DEMO)/logs
	$(BIN)/ftcollect info $(DEMO)/logs/fsds_ik1_s0_e0000.mcap
	$(BIN)/ftcollect convert $(DEMO)/logs --name demo --version 0.1.0 --out $(DEMO)/registry
	$(BIN)/ftcollect datasets verify $(DEMO)/registry/demo/0.1.0
	$(BIN)/ftcollect export-release $(DEMO)/registry/demo/0.1.0 --format lerobot --out $(DEMO)/lerobot
	$(BIN)/ftcollect train --data $(DEMO)/registry/demo/0.1.0 --configs fsds_ik1 --model mlp --hidden 256 \
		--epochs 20 --batch-size 256 --seed 0 --out $(DEMO)/runs/mlp256
	$(BIN)/ftcollect train --data $(DEMO)/registry/demo/0.1.0 --configs fsds_ik1 --model linear \
		--out $(DEMO)/runs/linear
	$(BIN)/ftcollect identify --data $(DEMO)/registry/demo/0.1.0 --configs fsds_ik1 --out $(DEMO)/runs/gmo
	$(BIN)/ftcollect evaluate --model $(DEMO)/runs/mlp256 --model $(DEMO)/runs/linear --model $(DEMO)/runs/gmo \
		--data $(DEMO)/registry/demo/0.1.0 --configs fsds_ik1 --split test --out $(DEMO)/eval
	$(BIN)/ftcollect finetune --from $(DEMO)/runs/mlp256 --data $(DEMO)/registry/demo/0.1.0 --configs csds_ik1 \
		--base-share 0.2 --epochs 20 --batch-size 256 --seed 0 --out $(DEMO)/runs/mlp256-csds
	$(BIN)/ftcollect finetune --from $(DEMO)/runs/linear --data $(DEMO)/registry/demo/0.1.0 --configs csds_ik1 \
		--base-share 0.2 --out $(DEMO)/runs/linear-csds
	$(BIN)/ftcollect evaluate --model $(DEMO)/runs/mlp256 --model $(DEMO)/runs/mlp256-csds \
		--model $(DEMO)/runs/linear --model $(DEMO)/runs/linear-csds --model $(DEMO)/runs/gmo \
		--data $(DEMO)/registry/demo/0.1.0 --configs csds_ik1 --split test --out $(DEMO)/eval-csds
	$(BIN)/ftcollect export --model $(DEMO)/runs/mlp256 --format onnx
	$(BIN)/ftcollect export --model $(DEMO)/runs/gmo

test: $(VENV)/.installed
	$(BIN)/python -m pytest

bench: $(VENV)/.installed
	$(BIN)/python benchmarks/bench_sim.py

# the paper's whole study on the simulated arm -> benchmarks/results/paper.md (SCALE=0.1: a tenth)
SCALE ?= 1
paper: $(VENV)/.installed
	$(BIN)/python benchmarks/reproduce_paper.py --scale $(SCALE)

clean:
	rm -rf $(VENV) build dist .pytest_cache $(DEMO) paper-study
