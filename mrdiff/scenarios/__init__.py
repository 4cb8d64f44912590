"""Scenarios (`scenario`: shipped YAML files of this package, or the user's by path) and the
per-robot problem sets drawn in a maze (`problem_sets`)."""
