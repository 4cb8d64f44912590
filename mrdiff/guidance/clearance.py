"""The wall-clearance term: the paper's open problem (its critic knows no walls).

-sum_t s_t^2 with the shortfall s_t = clamp(margin - sdf(p_t), 0, cap * margin) and the maze
SDF the R_obs metric uses, so ascent pushes states out of the walls' reach.
"""

from __future__ import annotations

import torch

from mrdiff.maze import Maze

__all__ = ["ClearanceTerm"]


class ClearanceTerm:
    """-sum of squared wall shortfalls of each robot's plan [R * N, H, 2]; cap None:
    uncapped."""

    acts_on = "robots"

    def __init__(self, maze: Maze, margin: float, cap: float | None):
        self.maze, self.margin, self.cap = maze, margin, cap

    def __call__(self, positions: torch.Tensor) -> torch.Tensor:
        # Capped, noisy early states far outside the arena are not pushed (an uncapped,
        # unclipped pull there made the sampler diverge).
        cap = None if self.cap is None else self.cap * self.margin
        shortfall = (self.margin - self.maze.sdf_torch(positions)).clamp(0.0, cap)
        return -shortfall.square().sum()
