# Every target creates the virtual environment itself, so each works on a fresh machine.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# The fast CPU build of torch lies on these machines; it must be installed before anything pulls torch in.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.installed-dev

.PHONY: demo test test-slow lint format typecheck bench reproduce install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python setup.cfg pyproject.toml
	$(BIN)/pip install --quiet "$(TORCH_SPEC)"
	$(BIN)/pip install --quiet -e ".[dev,tune]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/sb3-draco run

test: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" -n 2 -q

test-slow: $(STAMP)
	$(BIN)/pip install --quiet -e ".[dev,tune,zoo]"  # the rl-zoo3 test is slow-only
	$(BIN)/python -m pytest -m slow -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy sb3_draco envs tuning

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/python benchmarks/env_step.py
	$(BIN)/python benchmarks/view_step.py
	$(BIN)/python benchmarks/train_fps.py
	$(BIN)/python benchmarks/population_fps.py

reproduce: $(STAMP)
	$(BIN)/python scripts/reproduce.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
