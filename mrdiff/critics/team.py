"""A team-size-free critic: V of any N >= 2 robots, invariant to their order.

The joint critic (mrdiff/critics/joint.py) reads a fixed layout of exactly N robots. This one reads
the team state of `mrdiff.joint_state.team_state`, one row per robot, and is built from
pieces that do not care how many rows there are or in which order:

- each robot's neighbourhood is a sum over the other robots of radial-basis features of
  their distance d_ij (8 Gaussians, centres 0 to 3 m), each also weighted by the unit
  direction to the other robot and by the closing speed: 32 numbers, the same for any
  order of the others. No per-pair network: the pair cost is a few products per pair, so
  the U-Net, not the critic, sets the planning cost up to 32 robots
  (`benchmarks.performance.planning_scale`);
- one shared per-robot network maps [own 6 features | neighbourhood 32 | log N] to two
  numbers (a_i, b_i);
- V = mean_i a_i + sum_i b_i: the team reward has terms that are means over robots
  (formation error, progress) and one that is a sum over close pairs, which grows with N.

Absent robots of a padded team (presence flag 0) add nothing anywhere.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from mrdiff.joint_state import TEAM_FEATURES, team_state

__all__ = [
    "SetValueNet",
    "SetCritic",
    "RBF_CENTRES",
    "PAIR_FEATURES",
    "pair_geometry",
    "plain_neighbourhood",
]

RBF_CENTRES = tuple(float(c) for c in np.linspace(0.0, 3.0, 8))
"""Distances (m) of the radial basis; 3 m covers the 0.75 m penalty shell and two places."""
RBF_WIDTH = 0.375
"""Gaussian width (m): neighbouring centres overlap at about half height."""
PAIR_FEATURES = 4 * len(RBF_CENTRES)
"""Per robot: sum_j rbf, rbf * direction x, rbf * direction y, rbf * closing speed."""
_MIN_DISTANCE_SQ = 1e-6
"""Added under the square root: the distance stays differentiable where two robots meet."""
_EXP_FLOOR = -87.33
"""The basis's exponent is clamped here: exp of less (a result below float32's smallest
normal, pairs over 6.5 m apart) takes x86's slow path, for a basis of ~0."""


class SetValueNet(nn.Module):
    """Flat padded team states [..., M * TEAM_FEATURES] -> values [..., 1].

    The contract of `mrdiff.rl.ppo.mlp` (flat input, one output), so the PPO core trains it
    as the critic; M is any row count (a padded batch or one team).
    """

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.hidden = hidden
        layers = [
            nn.Linear(6 + PAIR_FEATURES + 1, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, 2),
        ]
        for layer in layers[::2]:
            nn.init.orthogonal_(layer.weight, np.sqrt(2))
            nn.init.zeros_(layer.bias)
        nn.init.orthogonal_(layers[-1].weight, 1.0)
        self.robot = nn.Sequential(*layers)
        self.register_buffer("centres", torch.tensor(RBF_CENTRES), persistent=False)

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        if flat.shape[-1] % TEAM_FEATURES:
            raise ValueError(
                f"a flat team state holds {TEAM_FEATURES} features per robot; got a last "
                f"dimension of {flat.shape[-1]}"
            )
        return self.team_value(flat.unflatten(-1, (-1, TEAM_FEATURES)))[..., None]

    def team_value(self, team: torch.Tensor) -> torch.Tensor:
        """team [..., M, TEAM_FEATURES] -> V [...] over the present robots."""
        own, position = team[..., :6], team[..., 6:8]
        velocity, present = team[..., 4:6], team[..., 8]
        count = present.sum(-1, keepdim=True)  # [..., 1]
        neighbourhood = self._neighbourhood(position, velocity, present)
        size = torch.log(count.clamp_min(1.0))[..., None].expand(*present.shape, 1)
        out = self.robot(torch.cat([own, neighbourhood, size], dim=-1))  # [..., M, 2]
        out = out * present[..., None]
        return out[..., 0].sum(-1) / count.squeeze(-1).clamp_min(1.0) + out[..., 1].sum(-1)

    def _neighbourhood(self, position, velocity, present) -> torch.Tensor:
        """[..., M, PAIR_FEATURES]: radial-basis features summed over the other robots.

        With a gradient to take in positions or velocities (the guide), the written gradient
        of `_Neighbourhood`; without (MAPPO's training, evaluation), plain autograd ops:
        MAPPO's training depends on their rounding, which the written forward does not keep
        (docs/decisions.md, "Close to the hardware")."""
        m = present.shape[-1]
        others = present[..., None, :] * (1 - torch.eye(m, dtype=present.dtype))  # j != i, present
        if torch.is_grad_enabled() and (position.requires_grad or velocity.requires_grad):
            return _Neighbourhood.apply(position, velocity, others, self.centres).flatten(-2)
        return plain_neighbourhood(position, velocity, others, self.centres)


def pair_geometry(position, velocity):
    """Per pair i, j of [..., M, 2] positions and velocities: the distance [..., i, j], the
    unit direction from i to j and the velocity of j relative to i [..., i, j, 2]."""
    offset = position[..., None, :, :] - position[..., :, None, :]  # p_j - p_i
    distance = (offset.square().sum(-1) + _MIN_DISTANCE_SQ).sqrt()
    direction = offset / distance[..., None]
    return distance, direction, velocity[..., None, :, :] - velocity[..., :, None, :]


def plain_neighbourhood(position, velocity, others, centres) -> torch.Tensor:
    """[..., M, PAIR_FEATURES] in plain autograd ops: forward-only calls take it, and it is
    the reference the written gradient is measured against
    (`benchmarks.performance.critic_speed`)."""
    distance, direction, relative = pair_geometry(position, velocity)
    closing = -(relative * direction).sum(-1)
    scaled = (distance[..., None] - centres) / RBF_WIDTH
    basis = torch.exp(-scaled * scaled)  # [..., i, j, K]
    # Per pair (1, direction x, direction y, closing speed), masked, summed against the
    # basis over j in one contraction.
    pair = torch.stack([torch.ones_like(closing), *direction.unbind(-1), closing], dim=-1)
    return torch.einsum("...ijk,...ijf->...ifk", basis, pair * others[..., None]).flatten(-2)


class _Neighbourhood(torch.autograd.Function):
    """sum_j basis_ijk * (1, u_ij, closing_ij)_f * others_ij -> [..., i, f, k], with its
    gradient in positions and velocities written out.

    The pair tensors [..., i, j, K] are the guide's cost at 16 robots; autograd kept a dozen
    of them and passed over them twice as often. Here the forward makes the basis once and
    the backward reads it, z and the pair terms: two batched matmuls and three passes.
    """

    @staticmethod
    def forward(ctx, position, velocity, others, centres):
        distance, direction, relative = pair_geometry(position, velocity)
        closing = -(relative * direction).sum(-1)
        z = (distance / RBF_WIDTH)[..., None] - centres / RBF_WIDTH  # [..., i, j, K]
        basis = torch.exp(z.square().neg_().clamp_min_(_EXP_FLOOR))
        # Per pair (1, direction x, direction y, closing speed), masked: [..., i, j, 4].
        pair = torch.cat(
            [others[..., None], direction * others[..., None], (closing * others)[..., None]], -1
        )
        ctx.save_for_backward(basis, z, pair, direction, distance, relative, others)
        return pair.transpose(-1, -2) @ basis  # [..., i, 4, K]

    @staticmethod
    def backward(ctx, grad):
        basis, z, pair, direction, distance, relative, others = ctx.saved_tensors
        grad_pair = basis @ grad.transpose(-1, -2)  # [..., i, j, 4]
        grad_basis = (pair @ grad).mul_(basis).mul_(z)  # times d basis / d z over -2
        grad_distance = grad_basis.sum(-1) * (-2.0 / RBF_WIDTH)
        grad_closing = grad_pair[..., 3] * others
        grad_direction = (
            grad_pair[..., 1:3] * others[..., None] - grad_closing[..., None] * relative
        )
        grad_relative = -grad_closing[..., None] * direction
        # direction = offset / distance: its gradient is projected off the direction.
        along = (grad_direction * direction).sum(-1, keepdim=True)
        grad_offset = (grad_direction - along * direction) / distance[..., None]
        grad_offset = grad_offset + grad_distance[..., None] * direction
        grad_position = grad_offset.sum(-3) - grad_offset.sum(-2)  # p_j gains, p_i loses
        grad_velocity = grad_relative.sum(-3) - grad_relative.sum(-2)
        return grad_position, grad_velocity, None, None


class SetCritic(nn.Module):
    """V_phi of any team of N >= 2 robots; the same interface as `mrdiff.critics.joint.Critic`."""

    n_agents = None
    """No fixed team size (the joint critic's is an int)."""

    def __init__(self, *, hidden: int = 128):
        super().__init__()
        self.net = SetValueNet(hidden)

    def check_team(self, n_robots: int) -> None:
        if n_robots < 2:
            raise ValueError(f"the set critic needs a team of at least 2 robots, got {n_robots}")

    def forward(self, team: torch.Tensor) -> torch.Tensor:
        """team states [..., N, TEAM_FEATURES] -> values [...]."""
        self.check_team(team.shape[-2])
        return self.net.team_value(team)

    def state_value(
        self,
        positions: torch.Tensor,
        velocities: torch.Tensor,
        target: torch.Tensor,
        offsets: torch.Tensor,
    ) -> torch.Tensor:
        """V of robots at positions and velocities [..., N, 2]; target [..., 2]; -> [...]."""
        dtype = next(self.parameters()).dtype
        return self(team_state(positions, velocities, target, offsets).to(dtype))
