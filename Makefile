# Quick start: `make demo` then `make test`. Both create .venv and install on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# e.g. TORCH_INDEX=https://download.pytorch.org/whl/cpu for torch's CPU-only build (docs/plume-model.md)
TORCH_INDEX ?=

.PHONY: demo test bench bench-swarm clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(if $(TORCH_INDEX),$(BIN)/pip install --quiet torch==2.13.0 --index-url $(TORCH_INDEX))
	$(BIN)/pip install --quiet -e '.[test,ddpm]'
	# compile the numba kernels once into their cache, so that the processes of a first swarm load them
	$(BIN)/python -m tools.warm_kernels
	touch $(STAMP)

# a 3-robot uncalibrated belief-sharing mission: the world and each robot a separate process over Zenoh
demo: $(STAMP)
	$(BIN)/swarm-up --robots 3 --out out/demo

# lint and format (ruff), the type checker on the pure core (mypy), then the suite
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m mypy
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_wind.py
	$(BIN)/python benchmarks/bench_plume.py --wind lbm
	$(BIN)/python benchmarks/bench_gas.py
	$(BIN)/python benchmarks/bench_world.py
	$(BIN)/python benchmarks/bench_plume_match.py --average-s 300

# the swarm's benchmarks (processes over Zenoh; run on an otherwise idle machine)
bench-swarm: $(STAMP)
	$(BIN)/python benchmarks/bench_codecs.py --seeds 3 --out docs/benchmarks-codecs.md
	$(BIN)/python benchmarks/bench_swarm.py --out docs/benchmarks-swarm.md
	$(BIN)/python benchmarks/bench_scalability.py --out docs/scalability.md --plot docs/img/scalability.png

clean:
	rm -rf $(VENV) out .pytest_cache
