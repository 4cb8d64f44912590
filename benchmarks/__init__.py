"""Measurements of mrdiff and its pipeline, run from the repository root as modules:
`python -m benchmarks.performance.NAME` (speed and memory), `python -m
benchmarks.studies.NAME` (what a method or a setting does to the results) and `python -m
benchmarks.tools.NAME` (checks a user runs on their own maze or scenario). What they share
is `benchmarks.common`; benchmarks/README.md maps them."""
