"""The MLP that the PPO actor, the PPO critic and the joint MAPPO critic share."""

from __future__ import annotations

import numpy as np
from torch import nn


def mlp(n_in: int, n_out: int, hidden: int, out_gain: float) -> nn.Sequential:
    """Two tanh layers of `hidden` units, orthogonal weights (gain sqrt 2, the output's
    out_gain) and zero biases, as CleanRL's PPO initialises them."""
    layers = [nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh()]
    layers.append(nn.Linear(hidden, n_out))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            nn.init.orthogonal_(layer.weight, np.sqrt(2))
            nn.init.zeros_(layer.bias)
    nn.init.orthogonal_(layers[-1].weight, out_gain)
    return nn.Sequential(*layers)
