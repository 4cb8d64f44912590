"""The value term: V(X) of the joint plan under the MAPPO critic, the paper's guide.

V(X) = mean_t V_phi(joint_state(p_t, v_t, target, offsets))
(`mrdiff.critics.joint.trajectory_value`, the joint state the formation env's `state()` gives
the critic in training), summed over repeats; ascent raises it.
"""

from __future__ import annotations

import torch

from mrdiff.critics.joint import AnyCritic, trajectory_value

__all__ = ["ValueTerm"]


class ValueTerm:
    """The critic's value of joint plans [R, N, H, 2], summed over the R repeats."""

    def __init__(self, critic: AnyCritic, target: torch.Tensor, offsets: torch.Tensor):
        self.critic = critic
        self.target = torch.as_tensor(target, dtype=torch.float32)
        self.offsets = torch.as_tensor(offsets, dtype=torch.float32)

    def __call__(self, joint: torch.Tensor) -> torch.Tensor:
        return trajectory_value(self.critic, joint, self.target, self.offsets).sum()
