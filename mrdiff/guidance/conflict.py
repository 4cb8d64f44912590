"""The conflict term: keeps a robot's states off other robots' states near the same time.

The cost conflict-based search over a diffusion model gives a robot it replans (MMD): for
each row's plan p [H, 2] and the fixed plans q_k [H, 2] of the robots it conflicts with,
C = sum over t, k and |d| <= window of s(p_t - q_k,t+d)^2, with s the separation hinge
(`mrdiff.guidance.separation.shortfall`). The window lets the robot keep clear of where the
others are a little before and after, so that a re-timing afterwards keeps it apart too.
"""

from __future__ import annotations

import torch

from mrdiff.guidance.separation import shortfall

__all__ = ["conflict_cost", "ConflictTerm"]


def conflict_cost(
    plans: torch.Tensor, fixed: torch.Tensor, margin: float, window: int
) -> torch.Tensor:
    """C per row [B] of plans [B, H, 2] against fixed [B, K, H, 2] (K plans per row)."""
    if margin <= 0 or window < 0:
        raise ValueError(f"need margin > 0 and window >= 0, got {margin}, {window}")
    if fixed.shape[0] != plans.shape[0] or fixed.shape[2:] != plans.shape[1:]:
        raise ValueError(
            f"fixed must be [{plans.shape[0]}, K, {plans.shape[1]}, 2], got {tuple(fixed.shape)}"
        )
    fixed = fixed.to(plans)
    horizon = plans.shape[1]
    cost = plans.new_zeros(plans.shape[0])
    for shift in range(-window, window + 1):
        # Row t of the plan against row t + shift of the others, where both exist.
        mine = plans[:, max(0, -shift) : horizon - max(0, shift)]
        theirs = fixed[:, :, max(0, shift) : horizon + min(0, shift)]
        cost = cost + shortfall(mine[:, None] - theirs, margin).square().sum((1, 2))
    return cost


class ConflictTerm:
    """-conflict_cost of robots planned alone [B, H, 2], summed over rows."""

    acts_on = "robots"

    def __init__(self, fixed: torch.Tensor, margin: float, window: int):
        self.fixed = torch.as_tensor(fixed, dtype=torch.float32)
        self.margin, self.window = margin, window

    def __call__(self, plans: torch.Tensor) -> torch.Tensor:
        return -conflict_cost(plans, self.fixed, self.margin, self.window).sum()
