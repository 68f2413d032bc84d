# Quick start: `make demo` then `make test`. Both create .venv and install on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

# a 3-robot uncalibrated belief-sharing mission: the world and each robot a separate process over Zenoh
demo: $(STAMP)
	$(BIN)/swarm-up --robots 3 --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_wind.py
	$(BIN)/python benchmarks/bench_plume.py --wind lbm
	$(BIN)/python benchmarks/bench_gas.py
	$(BIN)/python benchmarks/bench_world.py
	$(BIN)/python benchmarks/bench_plume_match.py --average-s 300

clean:
	rm -rf $(VENV) out .pytest_cache
