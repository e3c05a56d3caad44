# Set-up and main jobs. Every target creates .venv and installs the package when needed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: run lint test bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/rrc-opt run

lint: $(STAMP)
	$(VENV)/bin/ruff check rrc_opt tests benchmarks
	$(VENV)/bin/mypy

test: lint
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) benchmarks/bench_model.py
	$(PY) benchmarks/bench_grasp.py
	$(PY) benchmarks/bench_forces.py
	$(PY) benchmarks/bench_planning.py
	$(PY) benchmarks/rrt_vs_optimised.py
	$(PY) benchmarks/bench_episode.py
	$(PY) benchmarks/bench_turn.py

clean:
	rm -rf $(VENV) build *.egg-info
