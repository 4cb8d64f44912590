load_from:
  - python_module: pipeline
  - python_module: pipeline.sweeps
  - python_module: pipeline.seed_runs
  - python_module: pipeline.problem_sets
