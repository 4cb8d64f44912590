"""The MAPPO critic V_phi as a plain torch module, and V(X) of a joint trajectory X.

The critic is rebuilt from the dict `mrdiff.rl.mappo.train_mappo` stores (the critic's
state dict plus the config), so the guide needs neither the actor nor the env. The joint
critic's input is `mrdiff.joint_state.joint_state`, the function the env's `state()` uses;
the set critic (mrdiff/critics/team.py, any team size) reads `team_state`. Both are called
through `state_value(positions, velocities, target, offsets)`; on a diffusion trajectory
the velocities come from finite differences of the positions over the control period.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from torch import nn

from mrdiff.critics.networks import mlp
from mrdiff.critics.team import SetCritic
from mrdiff.joint_state import joint_state, joint_state_dim
from mrdiff.sim.car import SimConfig

__all__ = [
    "Critic",
    "AnyCritic",
    "critic_from_state",
    "finite_difference_velocities",
    "trajectory_value",
    "value_field",
    "overlap_pairs",
    "drifted_pairs",
    "overlap_preference",
    "separation_rates",
]

Reduction = Literal["mean", "sum"]
CONTROL_PERIOD = SimConfig().control_period
"""Seconds between consecutive trajectory states (the env's control period)."""


class Critic(nn.Module):
    """V_phi: joint states [..., D] -> values [...], D = joint_state_dim(n_agents).

    The layout is ActorCritic.critic's (the same `mlp`), so its state dict loads as is.
    """

    def __init__(self, n_agents: int, *, hidden: int = 128):
        super().__init__()
        self.n_agents = n_agents
        self.state_dim = joint_state_dim(n_agents)
        self.net = mlp(self.state_dim, 1, hidden, out_gain=1.0)

    def check_team(self, n_robots: int) -> None:
        if n_robots != self.n_agents:
            raise ValueError(
                f"the critic was trained for {self.n_agents} robots; this plan has {n_robots} "
                "(the set critic, mappo_critic's `critic: set`, takes any team size)"
            )

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        if state.shape[-1] != self.state_dim:
            raise ValueError(
                f"joint state must be [..., {self.state_dim}] for {self.n_agents} robots, "
                f"got {tuple(state.shape)}"
            )
        return self.net(state).squeeze(-1)

    def state_value(
        self,
        positions: torch.Tensor,
        velocities: torch.Tensor,
        target: torch.Tensor,
        offsets: torch.Tensor,
    ) -> torch.Tensor:
        """V of robots at positions and velocities [..., N, 2]; target [..., 2]; -> [...]."""
        return self(self._cast(joint_state(positions, velocities, target, offsets)))

    def _cast(self, state: torch.Tensor) -> torch.Tensor:
        return state.to(next(self.parameters()).dtype)


AnyCritic = Critic | SetCritic
"""Either critic: both have check_team(n) and state_value(positions, velocities, target,
offsets)."""


def critic_from_state(stored: dict) -> AnyCritic:
    """The trained critic (eval mode) from `train_mappo`'s dict: joint or set, as trained."""
    config = stored["config"]
    if config.get("critic", "joint") == "set":
        critic = SetCritic(hidden=config["set_hidden"])
    else:
        critic = Critic(stored["dims"]["n_agents"], hidden=config["ppo"]["hidden"])
    critic.net.load_state_dict(stored["critic_state_dict"])
    return critic.eval()


def finite_difference_velocities(
    positions: torch.Tensor, control_period: float = CONTROL_PERIOD
) -> torch.Tensor:
    """Velocities [..., H, 2] of positions [..., H, 2] (time on dim -2), H >= 2.

    Central differences inside, one-sided at the two ends (second- and first-order
    accurate, as numpy.gradient); a trajectory held at its goal reads zero velocity.
    """
    horizon = positions.shape[-2]
    if horizon < 2:
        raise ValueError(f"need at least 2 states to difference, got H = {horizon}")
    if control_period <= 0:
        raise ValueError(f"control_period must be positive, got {control_period}")
    first = positions[..., 1:2, :] - positions[..., 0:1, :]
    inner = (positions[..., 2:, :] - positions[..., :-2, :]) / 2
    last = positions[..., -1:, :] - positions[..., -2:-1, :]
    return torch.cat([first, inner, last], dim=-2) / control_period


def trajectory_value(
    critic: AnyCritic,
    positions: torch.Tensor,
    target: torch.Tensor,
    offsets: torch.Tensor,
    control_period: float = CONTROL_PERIOD,
    *,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """V(X) of joint trajectories: positions [..., N, H, 2] (x, y of each robot's states).

    target: [..., 2] or [2], the group's shared target; offsets: [N, 2]. Each timestep's
    joint state s_t = joint_state(p_t, v_t, target, offsets) uses finite-difference
    velocities v_t, and V(X) = mean_t V_phi(s_t) (reduction "mean": a value on the critic's
    own scale, each state's gradient weighted 1/H) or sum_t V_phi(s_t) ("sum": each state's
    gradient is its own dV/ds). Returns [...]; differentiable in positions.
    """
    if reduction not in ("mean", "sum"):
        raise ValueError(f"reduction must be 'mean' or 'sum', got {reduction!r}")
    if positions.ndim < 3 or positions.shape[-1] != 2:
        raise ValueError(
            f"positions must be [..., N, H, 2] (slice x, y off the state), got "
            f"{tuple(positions.shape)}"
        )
    critic.check_team(positions.shape[-3])
    velocities = finite_difference_velocities(positions, control_period)
    # The state wants robots on dim -2: [..., H, N, 2]; the target broadcasts over H.
    values = critic.state_value(
        positions.transpose(-2, -3),
        velocities.transpose(-2, -3),
        target.to(positions)[..., None, :],
        offsets.to(positions),
    )  # [..., H]
    return values.mean(-1) if reduction == "mean" else values.sum(-1)


def value_field(
    critic: AnyCritic,
    positions: np.ndarray,
    robot: int,
    target: np.ndarray,
    offsets: np.ndarray,
    *,
    centre: np.ndarray | None = None,
    half_width: float = 3.0,
    cells: int = 25,
) -> dict:
    """V and grad V over a grid of robot `robot`'s position, the others held fixed at rest.

    positions [N, 2]; the grid is centred on `centre` (default positions[robot]) with the
    given half width. Returns x [cells], y [cells], value [cells, cells] (rows are y) and
    grad [cells, cells, 2].
    """
    positions = np.asarray(positions, dtype=float)
    cx, cy = positions[robot] if centre is None else np.asarray(centre, dtype=float)
    xs = cx + np.linspace(-half_width, half_width, cells)
    ys = cy + np.linspace(-half_width, half_width, cells)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.repeat(positions[None], cells * cells, axis=0)
    grid[:, robot] = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    p = torch.tensor(grid, dtype=torch.float32, requires_grad=True)
    value = critic.state_value(
        p,
        torch.zeros_like(p),
        torch.as_tensor(target, dtype=torch.float32),
        torch.as_tensor(offsets, dtype=torch.float32),
    )
    (grad,) = torch.autograd.grad(value.sum(), p)
    return {
        "x": xs,
        "y": ys,
        "value": value.detach().numpy().reshape(cells, cells),
        "grad": grad[:, robot].numpy().reshape(cells, cells, 2),
    }


def overlap_pairs(
    count: int, offsets: np.ndarray, rng: np.random.Generator, *, gap: tuple = (0.0, 0.3)
) -> dict:
    """Paired joint configurations: robots in formation, and two of them overlapping.

    Per sample: centroid anywhere in the maze's range, target 2 to 35 m away, every robot
    near its place (centroid + offset, 0.1 m noise), one shared group velocity (0 to 2.5 m/s
    towards the target, 0.2 m/s noise per robot). The overlapping twin moves robots i != j
    to the midpoint of their places, `gap` metres apart along a random direction (the
    centroid stays put). Returns float32 tensors: formation and overlap positions
    [count, N, 2], velocities [count, N, 2], target [count, 2], and pair [count, 2] (i, j).
    """
    offsets = np.asarray(offsets, dtype=float)
    n = len(offsets)
    centroid = rng.uniform(-12.0, 12.0, (count, 2))
    heading = rng.uniform(-np.pi, np.pi, count)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    target = centroid + rng.uniform(2.0, 35.0, (count, 1)) * direction
    formation = centroid[:, None] + offsets + rng.normal(0.0, 0.1, (count, n, 2))
    speed = rng.uniform(0.0, 2.5, (count, 1, 1))
    velocities = speed * direction[:, None] + rng.normal(0.0, 0.2, (count, n, 2))
    pair = np.stack([rng.choice(n, 2, replace=False) for _ in range(count)])
    i, j, rows = pair[:, 0], pair[:, 1], np.arange(count)
    middle = (formation[rows, i] + formation[rows, j]) / 2
    angle = rng.uniform(-np.pi, np.pi, count)
    half = rng.uniform(*gap, (count, 1)) / 2 * np.stack([np.cos(angle), np.sin(angle)], -1)
    overlap = formation.copy()
    overlap[rows, i], overlap[rows, j] = middle + half, middle - half
    return {
        "formation": _f32(formation),
        "overlap": _f32(overlap),
        "velocities": _f32(velocities),
        "target": _f32(target),
        "pair": torch.as_tensor(pair),
    }


def drifted_pairs(
    count: int, offsets: np.ndarray, rng: np.random.Generator, *, gap: float = 0.3
) -> dict:
    """`overlap_pairs` samples where only robot j moved: it drifted from its place straight
    towards robot i's and stopped `gap` metres from robot i (two paths meeting).

    Adds "positions" [count, N, 2] (float32) to overlap_pairs' dict.
    """
    pairs = overlap_pairs(count, offsets, rng)
    positions = pairs["formation"].clone()
    rows, (i, j) = torch.arange(count), pairs["pair"].T
    towards_j = positions[rows, j] - positions[rows, i]
    positions[rows, j] = positions[rows, i] + gap * towards_j / towards_j.norm(dim=-1, keepdim=True)
    return {**pairs, "positions": positions}


def _f32(array: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(array, dtype=torch.float32)


def overlap_preference(
    critic: AnyCritic, offsets: np.ndarray, *, count: int = 1000, seed: int = 0
) -> float:
    """Share of `overlap_pairs` samples where V(formation) > V(two robots overlapping)."""
    pairs = overlap_pairs(count, offsets, np.random.default_rng(seed))
    args = (pairs["velocities"], pairs["target"], _f32(offsets))
    with torch.no_grad():
        good = critic.state_value(pairs["formation"], *args)
        bad = critic.state_value(pairs["overlap"], *args)
    return float((good > bad).float().mean())


def separation_rates(
    critic: AnyCritic, offsets: np.ndarray, *, count: int = 1000, seed: int = 0, gap: float = 0.3
) -> dict:
    """How grad V acts on the `drifted_pairs` (robots i, j `gap` apart).

    Shares of the samples where ascent on V increases |p_i - p_j| ("separating": (g_i - g_j)
    . (p_i - p_j) > 0), where robot i's own component points away from j ("robot_in_place")
    and robot j's away from i ("drifted_robot"); "finite": every gradient entry is finite.
    """
    pairs = drifted_pairs(count, offsets, np.random.default_rng(seed), gap=gap)
    positions = pairs["positions"].requires_grad_(True)
    value = critic.state_value(positions, pairs["velocities"], pairs["target"], _f32(offsets))
    (grad,) = torch.autograd.grad(value.sum(), positions)
    rows, (i, j) = torch.arange(count), pairs["pair"].T
    apart = (positions[rows, i] - positions[rows, j]).detach()
    away_i = (grad[rows, i] * apart).sum(-1)
    away_j = (grad[rows, j] * -apart).sum(-1)

    def share(mask: torch.Tensor) -> float:
        return float(mask.float().mean())

    return {
        "separating": share(away_i + away_j > 0),
        "robot_in_place": share(away_i > 0),
        "drifted_robot": share(away_j > 0),
        "finite": bool(torch.isfinite(grad).all()),
    }
