load_from:
  - python_module: pipeline
  - python_module: pipeline.sweeps
