"""The centralised joint state of N robots: one torch function for env, critic and guide.

The formation env's `state()`, the MAPPO critic's input and the value guide on diffusion
trajectories all call `joint_state`, so the critic sees the same features in training and
at planning time. It uses positions and velocities only (no heading): a diffusion
trajectory's velocities can then come from finite differences of its positions.

Per robot i (world frame), the block o_i holds
  formation error  (p_i - centroid) - offset_i           2
  to own goal      (target + offset_i - p_i) / goal_scale  2
  velocity         v_i / speed_scale                      2
  neighbours       p_j - p_i for j != i, in index order   2 (N - 1)
and the joint state is s = [o_1 | ... | o_N] (the paper's s = [o^1 || ... || o^N]).

The set critic (mrdiff/critics/team.py) takes any N, so it reads the *team state* instead:
per robot the first three features of o_i (6), then the position p_i (2, from which it
forms the pairs' relative positions) and a presence flag (1); a team padded to a fixed
size for training (`pad_team`) has rows of zeros, flag 0, after its robots.
"""

from __future__ import annotations

import torch

__all__ = [
    "joint_state",
    "joint_state_dim",
    "block_dim",
    "team_state",
    "pad_team",
    "TEAM_FEATURES",
    "GOAL_SCALE",
    "SPEED_SCALE",
]

GOAL_SCALE = 10.0
"""Metres that map to 1 in the to-goal feature (maze routes are up to ~50 m)."""
SPEED_SCALE = 3.0
"""m/s that map to 1 in the velocity feature (the car's top speed)."""
TEAM_FEATURES = 9
"""Features per robot in the team state: formation error, to goal, velocity, position, flag."""


def block_dim(n_robots: int) -> int:
    """Features per robot block."""
    return 6 + 2 * (n_robots - 1)


def joint_state_dim(n_robots: int) -> int:
    return n_robots * block_dim(n_robots)


def joint_state(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    target: torch.Tensor,
    offsets: torch.Tensor,
) -> torch.Tensor:
    """Joint state [..., N * block_dim(N)] of robots at positions and velocities [..., N, 2].

    target: [..., 2] the group's shared target; offsets: [N, 2] or [..., N, 2] each robot's
    place relative to the group centroid. Differentiable in every input.
    """
    n = positions.shape[-2]
    own = _own_features(positions, velocities, target, offsets)
    relative = positions[..., None, :, :] - positions[..., :, None, :]  # [..., i, j, 2]
    others = ~torch.eye(n, dtype=torch.bool, device=positions.device)
    neighbours = relative[..., others, :].reshape(*positions.shape[:-2], n, 2 * (n - 1))
    return torch.cat([own, neighbours], dim=-1).flatten(start_dim=-2)


def team_state(
    positions: torch.Tensor,
    velocities: torch.Tensor,
    target: torch.Tensor,
    offsets: torch.Tensor,
) -> torch.Tensor:
    """Team state [..., N, TEAM_FEATURES] of robots at positions, velocities [..., N, 2].

    The same inputs as `joint_state`; every robot's presence flag is 1.
    """
    own = _own_features(positions, velocities, target, offsets)
    flag = torch.ones_like(positions[..., :1])
    return torch.cat([own, positions, flag], dim=-1)


def pad_team(team: torch.Tensor, size: int) -> torch.Tensor:
    """team [..., N, TEAM_FEATURES] padded with absent robots (zeros, flag 0) to `size` rows."""
    n = team.shape[-2]
    if n > size:
        raise ValueError(f"cannot pad a team of {n} robots to {size}")
    padding = team.new_zeros((*team.shape[:-2], size - n, team.shape[-1]))
    return torch.cat([team, padding], dim=-2)


def _own_features(positions, velocities, target, offsets) -> torch.Tensor:
    """[..., N, 6]: formation error, to-goal and velocity of each robot (checked shapes)."""
    n = positions.shape[-2]
    if velocities.shape != positions.shape:
        raise ValueError(
            f"positions {tuple(positions.shape)} and velocities {tuple(velocities.shape)} "
            "must have the same shape [..., N, 2]"
        )
    if offsets.shape[-2:] != (n, 2):
        raise ValueError(f"offsets must be [N={n}, 2], got {tuple(offsets.shape)}")
    centroid = positions.mean(dim=-2, keepdim=True)
    formation_error = positions - centroid - offsets
    to_goal = (target[..., None, :] + offsets - positions) / GOAL_SCALE
    return torch.cat([formation_error, to_goal, velocities / SPEED_SCALE], dim=-1)
