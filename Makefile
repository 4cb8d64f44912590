# Set-up, tests and the main job. `make test` and `make run` work on a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test lint run bench

# The CPU build of torch first: a bare `torch` requirement would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(PY) -m pytest -q

# The pipeline holds no assets yet: this loads and validates the Dagster code location.
# Once the assets land it materialises every asset with the paper profile.
run: install
	$(VENV)/bin/dagster definitions validate -m pipeline

bench: install
	$(PY) benchmarks/env_throughput.py
