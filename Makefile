# Quick start: `make demo` (set up + the shipped model on a fisheye video it has not seen, about a
# minute), `make test` (set up + run the tests); `make demo-train` trains every model first (~13 min).
# Both create .venv when it is absent and install egopose with its dev extras; `make test` runs
# `make lint` first (ruff check, ruff format --check, mypy on src/). A CPU torch is
# installed first when the venv has none, so `torch>=2.4` never pulls a CUDA build (on the project
# machines `pip install torch==2.13.0` takes a local CPU wheel; override with TORCH_SPEC=...).
# Byte code is compiled once, on all cores, after the installs (pip compiles on one).

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.egopose-installed
DEMO_OUT ?= out/demo
DEMO_TRAIN_OUT ?= out/demo-train

.PHONY: demo demo-train test lint format bench clean setup

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip install --quiet --upgrade pip
	@$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install --quiet --no-compile "$(TORCH_SPEC)"
	@$(BIN)/python -m pip install --quiet --no-compile -e ".[dev]"
	@$(BIN)/python -m compileall -q -j 0 $(VENV)/lib > /dev/null || true  # as pip: skip files for newer Pythons
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/egopose demo --out $(DEMO_OUT)

demo-train: $(STAMP)
	$(BIN)/egopose demo --train --out $(DEMO_TRAIN_OUT)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff check --fix src tests benchmarks
	$(BIN)/ruff format src tests benchmarks

test: lint
	$(BIN)/python -m pytest -q -n auto

bench: $(STAMP)
	$(BIN)/python benchmarks/bvh_load.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
