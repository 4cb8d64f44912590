"""Figures: the maze with plans, samples and values, and the cars' executed runs."""
