# Quick start: `make demo` runs the main job on the bundled default scenario, `make test` runs the tests.
# Both create a local virtualenv (.venv) on first use. The CPU build of torch is pinned here, not in
# pyproject.toml, so users who bring their own torch keep it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH_CPU := torch==2.13.0

.PHONY: demo test lint bench clean

$(BIN)/flightuq: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q "$(TORCH_CPU)"
	$(BIN)/pip install -q -e ".[dev]"
	touch $@

demo: $(BIN)/flightuq
	$(BIN)/flightuq demo

test: $(BIN)/flightuq
	$(BIN)/python -m pytest -q

lint: $(BIN)/flightuq
	$(BIN)/ruff check flightuq tests tools
	$(BIN)/ruff format --check flightuq tests tools

# Speed figures as ratios measured in one run each (see README, Benchmarks).
bench: $(BIN)/flightuq
	$(BIN)/python tools/bench_env.py
	$(BIN)/python tools/bench_jsbsim.py
	$(BIN)/python tools/bench_recorder.py
	$(BIN)/python tools/bench_agent.py

clean:
	rm -rf $(VENV) build dist *.egg-info
