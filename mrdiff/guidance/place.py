"""The place term: the separation hinge between each robot's states, at every timestep, and
the places where the other robots stand still: their starts and their goals.

A path that keeps clear of them can be timed in any order (a robot that crosses another's goal
must otherwise pass before that robot arrives, and one that crosses another's start after it
leaves).
"""

from __future__ import annotations

import torch

from mrdiff.guidance.separation import shortfall

__all__ = ["place_cost", "PlaceTerm", "OthersPlacesTerm"]


def place_cost(positions: torch.Tensor, places: torch.Tensor, margin: float) -> torch.Tensor:
    """C per repeat [R] of positions [R, N, H, 2] and places [N, P, 2], robot j's P places
    (its start and goal): over each robot's states and each other robot's places."""
    if margin <= 0:
        raise ValueError(f"the place margin must be positive, got {margin}")
    n = positions.shape[1]
    if places.shape[0] != n:
        raise ValueError(f"places are given for {places.shape[0]} robots, the plans have {n}")
    places = places.to(positions)
    gap = positions[:, :, None, None] - places[None, None, :, :, None]  # [R, N, N, P, H, 2]
    others = 1.0 - torch.eye(n, dtype=positions.dtype)
    missing = shortfall(gap, margin).square().sum((3, 4))  # [R, N, N]
    return (missing * others).sum((1, 2))


class PlaceTerm:
    """-place_cost of joint plans [R, N, H, 2], summed over repeats; places [N, P, 2]."""

    def __init__(self, places: torch.Tensor, margin: float):
        self.places = torch.as_tensor(places, dtype=torch.float32)
        self.margin = margin

    def __call__(self, joint: torch.Tensor) -> torch.Tensor:
        return -place_cost(joint, self.places, self.margin).sum()


class OthersPlacesTerm:
    """The place term for robots planned alone: -sum over each row's plan [B, H, 2] of the
    squared shortfall to the places given for that row, points [B, Q, 2] (the other robots'
    starts and goals), summed over rows."""

    acts_on = "robots"

    def __init__(self, points: torch.Tensor, margin: float):
        if margin <= 0:
            raise ValueError(f"the place margin must be positive, got {margin}")
        self.points = torch.as_tensor(points, dtype=torch.float32)
        self.margin = margin

    def __call__(self, plans: torch.Tensor) -> torch.Tensor:
        if len(plans) != len(self.points):
            raise ValueError(f"places are given for {len(self.points)} rows, not {len(plans)}")
        gap = plans[:, None] - self.points[:, :, None].to(plans)  # [B, Q, H, 2]
        return -shortfall(gap, self.margin).square().sum()
