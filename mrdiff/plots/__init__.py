"""Matplotlib figures (no pyplot state): mazes, plans and results; the executed runs."""
