"""Shipped scenarios (YAML, package data) and the per-robot problem sets drawn in a maze."""
