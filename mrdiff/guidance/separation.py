"""The separation term: an analytic cost between robots' plans, the baseline a learned
critic must beat.

C(X) = sum over pairs and timesteps of s^2, with the shortfall s = clamp(margin - d, 0,
margin) and d the distance between the two robots' states at that timestep. No critic, no
training: pairs closer than `margin` are pushed apart along the line between them.
"""

from __future__ import annotations

import torch

__all__ = ["separation_cost", "shortfall", "SeparationTerm"]

_EPS = 1e-6  # keeps the gradient of a zero distance finite


def shortfall(gap: torch.Tensor, margin: float) -> torch.Tensor:
    """clamp(margin - |gap|, 0, margin) of gaps [..., 2] (the hinge both robot terms use)."""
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
    cost = shortfall(positions[:, i] - positions[:, j], margin).square().sum((1, 2))
    if fixed is not None and fixed.shape[1]:
        gap = positions[:, :, None] - fixed[:, None].to(positions)  # [R, N, K, H, 2]
        cost = cost + shortfall(gap, margin).square().sum((1, 2, 3))
    return cost


class SeparationTerm:
    """-C of joint plans [R, N, H, 2], summed over repeats; fixed [R, K, H, 2] plans (metres)
    already decided count as further partners of every robot of their repeat."""

    def __init__(self, margin: float, fixed: torch.Tensor | None = None):
        self.margin = margin
        self.fixed = None if fixed is None else torch.as_tensor(fixed, dtype=torch.float32)

    def __call__(self, joint: torch.Tensor) -> torch.Tensor:
        return -separation_cost(joint, self.margin, self.fixed).sum()
