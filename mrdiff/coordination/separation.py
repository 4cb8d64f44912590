"""An analytic separation cost between robots' plans: the baseline a learned critic must beat.

C(X) = sum over pairs and timesteps of s^2, with the shortfall s = clamp(margin - d, 0,
margin) and d the distance between the two robots' states at that timestep. No critic, no
training: pairs closer than `margin` are pushed apart along the line between them.

`place_cost` is the same hinge between each robot's states, at every timestep, and the
places where the other robots stand still: their starts and their goals. A path that keeps
clear of them can be timed in any order (a robot that crosses another's goal must otherwise
pass before that robot arrives, and one that crosses another's start after it leaves).
"""

from __future__ import annotations

import torch

__all__ = ["separation_cost", "place_cost"]

_EPS = 1e-6  # keeps the gradient of a zero distance finite


def _shortfall(gap: torch.Tensor, margin: float) -> torch.Tensor:
    distance = (gap.square().sum(-1) + _EPS).sqrt()
    return (margin - distance).clamp(0.0, margin)


def separation_cost(
    positions: torch.Tensor, margin: float, fixed: torch.Tensor | None = None
) -> torch.Tensor:
    """C per repeat [R] of positions [R, N, H, 2]: over the N robots' pairs, and with fixed
    [R, K, H, 2] also over each robot paired with each of the K fixed plans of its repeat."""
    if margin <= 0:
        raise ValueError(f"the separation margin must be positive, got {margin}")
    n = positions.shape[1]
    i, j = torch.triu_indices(n, n, offset=1)
    cost = _shortfall(positions[:, i] - positions[:, j], margin).square().sum((1, 2))
    if fixed is not None and fixed.shape[1]:
        gap = positions[:, :, None] - fixed[:, None].to(positions)  # [R, N, K, H, 2]
        cost = cost + _shortfall(gap, margin).square().sum((1, 2, 3))
    return cost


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
    shortfall = _shortfall(gap, margin).square().sum((3, 4))  # [R, N, N]
    return (shortfall * others).sum((1, 2))
