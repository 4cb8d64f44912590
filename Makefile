# Set-up, tests and the main job. `make test` and `make run` work on a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# Local state (docs/architecture.md, "Local state"): the Dagster instance and the MLflow
# store live here.
export MRDIFF_HOME ?= $(CURDIR)/.mrdiff
export DAGSTER_HOME ?= $(MRDIFF_HOME)/dagster
MLFLOW_URI = $${MLFLOW_TRACKING_URI:-sqlite:///$(MRDIFF_HOME)/mlflow.db}

.PHONY: install test lint run smoke rerun-stale sweep problems seed-study ui bench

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

# Two workers, a test file each at a time (files share fixtures), the slow files first and
# torch at one thread a worker (tests/conftest.py): 7-10 min on the 2-core machine.
test: lint
	$(PY) -m pytest -q -n 2 --dist loadfile

# The main job: every asset with the paper profile, then the summary of what it made and
# of its checks (also when a check failed; the exit status is the job's).
run: install
	mkdir -p $(DAGSTER_HOME) && touch $(DAGSTER_HOME)/dagster.yaml
	status=0; $(VENV)/bin/dagster asset materialize -m pipeline --select '*' \
		-c configs/paper.yaml || status=$$?; $(PY) -m pipeline.summary; exit $$status

# The same with the smoke profile (a couple of minutes).
smoke: install
	mkdir -p $(DAGSTER_HOME) && touch $(DAGSTER_HOME)/dagster.yaml
	status=0; $(VENV)/bin/dagster asset materialize -m pipeline --select '*' \
		-c configs/smoke.yaml || status=$$?; $(PY) -m pipeline.summary; exit $$status

# Rematerialise exactly the unsynced assets (a changed code_version, an upstream newer
# than the last run) and what depends on them; `python -m pipeline.stale` says why.
PROFILE ?= configs/paper.yaml
rerun-stale: install
	mkdir -p $(DAGSTER_HOME) && touch $(DAGSTER_HOME)/dagster.yaml
	@selection=$$($(PY) -m pipeline.stale --selection); \
	if [ -z "$$selection" ]; then echo "every asset is in sync"; exit 0; fi; \
	echo "rerunning $$selection"; status=0; \
	$(VENV)/bin/dagster asset materialize -m pipeline --select "$$selection" \
		-c $(PROFILE) || status=$$?; $(PY) -m pipeline.summary; exit $$status

# The lambda sweep on the validation scenarios (ring, convoy, convoy8, convoy16): every
# partition of lambda_sweep as its own run, one per core at a time, then
# lambda_sweep_summary (needs diffusion_checkpoint, mappo_critic).
sweep: install
	mkdir -p $(DAGSTER_HOME) && touch $(DAGSTER_HOME)/dagster.yaml
	$(PY) -m pipeline.sweeps

# The per-robot problem sets (configs/problems.yaml): every set of SPLIT planned by the model
# planner and the classical grid planner, one run per set, then judged (problem_table).
# Needs diffusion_checkpoint (make run). PROBLEMS_CONFIG: run config (e.g. problem_plans' count).
SPLIT ?= validation
PROBLEMS_CONFIG ?=
problems: install
	mkdir -p $(DAGSTER_HOME) && touch $(DAGSTER_HOME)/dagster.yaml
	$(PY) -m pipeline.problem_sets --split $(SPLIT) $(if $(PROBLEMS_CONFIG),-c $(PROBLEMS_CONFIG))

# The seed study (pipeline/seed_runs.py): SEEDS retrained and planned, one run per seed on a
# dask cluster (2 local workers, or $MRDIFF_DASK_SCHEDULER), then seed_study/summary.
# SEED_PLANS: joint plans of every method per scenario and seed (empty: the profile's).
SEEDS ?= 0,1,2,3,4
SEED_PLANS ?=
seed-study: install
	mkdir -p $(DAGSTER_HOME) && touch $(DAGSTER_HOME)/dagster.yaml
	$(PY) -m pipeline.seed_runs --seeds $(SEEDS) -c $(PROFILE) $(if $(SEED_PLANS),--plans $(SEED_PLANS))

# Dagster UI on http://127.0.0.1:3000 and MLflow UI on http://127.0.0.1:5000, same state;
# once both answer, pipeline.ui prints the asset graph's and the runs table's direct URLs.
ui: install
	mkdir -p $(DAGSTER_HOME) $(MRDIFF_HOME)/mlartifacts && touch $(DAGSTER_HOME)/dagster.yaml
	trap 'kill 0' EXIT; \
	$(VENV)/bin/mlflow ui --host 127.0.0.1 --port 5000 --backend-store-uri "$(MLFLOW_URI)" \
		--default-artifact-root "file://$(MRDIFF_HOME)/mlartifacts" & \
	$(PY) -m pipeline.ui --wait 180 & \
	$(VENV)/bin/dagster dev -w workspace.yaml -h 127.0.0.1 -p 3000

# The main benchmarks (benchmarks/README.md): speed and memory from code, then what reads
# the store of `make run` (and `make sweep`).
bench: install
	$(PY) -m benchmarks.performance.env_throughput
	$(PY) -m benchmarks.performance.ppo_reference
	$(PY) -m benchmarks.performance.diffusion_speed
	$(PY) -m benchmarks.performance.hardware_limit
	$(PY) -m benchmarks.performance.training_step
	$(PY) -m benchmarks.performance.critic_speed
	$(PY) -m benchmarks.performance.sampling_call
	$(PY) -m benchmarks.performance.subnormals --mappo 200000
	$(PY) -m benchmarks.performance.mappo_speed
	$(PY) -m benchmarks.performance.execution_speed   # route plans; --store: the latest guided_plans
	$(PY) -m benchmarks.performance.planning_scale   # needs diffusion_checkpoint and the set mappo_critic
	$(PY) -m benchmarks.performance.guide_gradient   # needs diffusion_checkpoint and the set mappo_critic
	$(PY) -m benchmarks.performance.replan_stored   # needs a make run's guided_plans
	$(PY) -m benchmarks.studies.guidance_sweep   # needs diffusion_checkpoint and mappo_critic (make run)
	$(PY) -m benchmarks.studies.diffusion_quality   # needs diffusion_checkpoint and trajectories
	$(PY) -m benchmarks.studies.diffusion_end_trace   # needs diffusion_checkpoint and trajectories
	$(PY) -m benchmarks.studies.diffusion_smoothing   # needs diffusion_checkpoint
	$(PY) -m benchmarks.studies.interference_anatomy   # needs guided_plans
	$(PY) -m benchmarks.studies.guidance_anatomy   # needs diffusion_checkpoint and mappo_critic
	$(PY) -m benchmarks.studies.team_tradeoff   # needs lambda_sweep_summary (make sweep)
	$(PY) -m benchmarks.studies.coordination_scale   # needs diffusion_checkpoint and the set mappo_critic
	$(PY) -m benchmarks.studies.sampling_steps   # needs diffusion_checkpoint and the set mappo_critic
