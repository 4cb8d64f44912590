"""N cars in open space reaching a shared target in formation: PettingZoo env and its batch.

## Description
N cars (default 4) start around a random centroid and drive to a shared target; robot i's
place is the group centroid plus offsets[i] (default the paper's 1.5 m cross), so its own
goal is target + offsets[i]. No walls. Reachable as
`mrdiff.envs.formation_v0.parallel_env(n_agents=4, ...)`.

## Action space (per agent)
Box(-1, 1, (2,)): (throttle, steering), as in MazeNav.

## Observation space (per agent)
Agent i's block of the joint state (mrdiff/joint_state.py) with every 2-vector rotated into
the robot's frame, then the previous action (2). With `neighbours = k` the block's
neighbour part is instead the k nearest other robots' relative position and velocity and a
presence flag (5 k, zeros past N - 1): the same width for every team size, for a shared
actor over teams of 2 to 16 (the set critic's training, docs/decisions.md).

## State
`state()` is `joint_state(positions, velocities, target, offsets)`: world frame, the same
function the critic and the value guide use; `team_state()` is the set critic's input.

## Rewards (one team reward, given to every agent)
  - formation_weight * mean_i |formation error_i|
  + progress_weight * drop in mean_i |goal_i - p_i| this step
  - proximity_weight * (number of pairs closer than proximity_radius)
  - step_cost
  + success_bonus when every robot is within goal_radius of its goal

## Episode end
Terminates for all agents on success; truncates after max_steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from pettingzoo import ParallelEnv

from mrdiff.bounds import Count, Ge, NonNegative, Positive
from mrdiff.envs.common import single_threaded, with_overrides
from mrdiff.joint_state import (
    SPEED_SCALE,
    block_dim,
    joint_state,
    joint_state_dim,
    team_state,
)
from mrdiff.sim.batch import BatchSim
from mrdiff.sim.car import ROBOT_RADIUS, SimConfig
from mrdiff.sim.worlds import open_world

__all__ = [
    "FormationConfig",
    "FormationVecEnv",
    "FormationEnv",
    "PAPER_OFFSETS",
    "grid_offsets",
]

PAPER_OFFSETS = ((1.5, 0.0), (0.0, 1.5), (-1.5, 0.0), (0.0, -1.5))
"""The paper scenario: robot i sits 1.5 m from the group centroid, one per direction."""
FORMATION_SPACING = 1.5
"""Metres between neighbouring places of a grid formation (the paper's offset)."""


def grid_offsets(n: int, spacing: float = FORMATION_SPACING) -> np.ndarray:
    """Places [n, 2] of n robots on a grid of ceil(sqrt(n)) columns, `spacing` apart, rows
    filled from the front and the whole centred on the centroid."""
    columns = int(np.ceil(np.sqrt(n)))
    index = np.arange(n)
    places = spacing * np.stack([index % columns, index // columns], axis=-1).astype(float)
    return places - places.mean(axis=0)


_OBS_BOUND = 100.0


@dataclass(frozen=True)
class FormationConfig:
    """Everything that defines the formation task."""

    n_agents: Annotated[int, Ge(2)] = 4
    """Number of robots N."""
    offsets: tuple[tuple[float, float], ...] | None = None
    """Per-robot place relative to the centroid [(x, y)]; None: the paper's cross for 4
    robots, a grid 1.5 m apart otherwise (`grid_offsets`)."""
    neighbours: Count | None = None
    """Observe this many nearest other robots (a width fixed across team sizes); None:
    every other robot in index order, as the joint state's block."""
    target_distance: tuple[NonNegative, NonNegative] = (2.0, 20.0)
    """Range of the start-centroid to target distance (m), sampled uniformly."""
    spawn_spread: tuple[NonNegative, NonNegative] = (0.0, 1.5)
    """Robots spawn at centroid + offsets * u, u uniform in this range: 0 is a crowd."""
    spawn_noise: NonNegative = 0.5
    """Standard deviation of extra spawn jitter (m)."""
    min_spawn_separation: NonNegative = 2 * ROBOT_RADIUS + 0.05
    """Spawned robot centres are at least this far apart (m)."""
    goal_radius: Positive = 0.5
    """Success when every robot is this close to its own goal (m)."""
    max_steps: Count = 200
    """Episode step limit (one step is the control period, 0.14 s)."""
    proximity_radius: NonNegative = 2 * ROBOT_RADIUS
    """Pairs of robots closer than this (m) are penalised every step; the default is the
    paper's rho_agent = 0.508 m."""
    formation_weight: NonNegative = 0.05
    """Penalty per metre of mean formation error."""
    progress_weight: NonNegative = 1.0
    """Reward per metre drop of the mean distance to the robots' own goals."""
    proximity_weight: NonNegative = 0.5
    """Penalty per pair of robots closer than proximity_radius."""
    step_cost: NonNegative = 0.01
    """Reward subtracted every step."""
    success_bonus: NonNegative = 10.0
    """Reward when every robot is at its goal."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Physics and control timing."""

    def __post_init__(self) -> None:
        if self.n_agents < 2:
            raise ValueError(f"n_agents must be >= 2, got {self.n_agents}")
        if self.offsets is not None and np.shape(self.offsets) != (self.n_agents, 2):
            raise ValueError(
                f"offsets must be {self.n_agents} pairs (x, y), got shape {np.shape(self.offsets)}"
            )
        lo, hi = self.target_distance
        if not 0 <= lo <= hi:
            raise ValueError(f"target_distance must be (lo, hi) with 0 <= lo <= hi, got {lo, hi}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.neighbours is not None and self.neighbours < 1:
            raise ValueError(f"neighbours must be >= 1 or None, got {self.neighbours}")

    def offset_array(self) -> np.ndarray:
        if self.offsets is not None:
            return np.asarray(self.offsets, dtype=float)
        if self.n_agents == 4:
            return np.asarray(PAPER_OFFSETS, dtype=float)
        return grid_offsets(self.n_agents)

    @property
    def obs_dim(self) -> int:
        if self.neighbours is not None:
            return 6 + 5 * self.neighbours + 2
        return block_dim(self.n_agents) + 2


def _config(config: FormationConfig | None, overrides: dict) -> FormationConfig:
    return with_overrides(FormationConfig, config, overrides, what="formation")


def _rotate_pairs(blocks: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate every consecutive (x, y) pair of blocks [..., 2k] by -yaw [...]."""
    pairs = blocks.reshape(*blocks.shape[:-1], -1, 2)
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    x, y = pairs[..., 0], pairs[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1).reshape(blocks.shape)


class FormationVecEnv:
    """num_envs formation episodes on one batched simulator; arrays are [num_envs, N, ...].

    Same-step autoreset as MazeNavVecEnv: `step` returns the observation after the reset
    for finished copies and their last observation and state in info.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, config: FormationConfig | None = None, **overrides):
        self.config = cfg = _config(config, overrides)
        self.num_envs, self.n_agents = num_envs, cfg.n_agents
        self.offsets = cfg.offset_array()
        self.sim = BatchSim(open_world(cfg.n_agents, cfg.sim), num_envs, cfg.n_agents, cfg.sim)
        self.single_observation_space = gym.spaces.Box(
            -_OBS_BOUND, _OBS_BOUND, (cfg.obs_dim,), np.float32
        )
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        dim = joint_state_dim(cfg.n_agents)
        self.state_space = gym.spaces.Box(-_OBS_BOUND, _OBS_BOUND, (dim,), np.float32)
        self.targets = np.zeros((num_envs, 2))
        self._prev_action = np.zeros((num_envs, cfg.n_agents, 2))
        self._prev_goal_distance = np.zeros(num_envs)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._return = np.zeros(num_envs)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every copy; returns (obs [num_envs, N, obs_dim], state [num_envs, dim]).

        options may fix "poses" [num_envs, N, 3] = (x, y, yaw) and "targets" [num_envs, 2].
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._reset_ids(np.arange(self.num_envs), options or {})
        return self._observe(), self.state()

    def _spawn(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Start poses [k, N, 3] and targets [k, 2], robots at least min separation apart."""
        cfg, n = self.config, self.n_agents
        centre = self._rng.uniform(-5.0, 5.0, (k, 2))
        poses = np.zeros((k, n, 3))
        for j in range(k):
            for _attempt in range(100):
                spread = self._rng.uniform(*cfg.spawn_spread)
                xy = (
                    centre[j] + self.offsets * spread + self._rng.normal(0, cfg.spawn_noise, (n, 2))
                )
                gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(n) * 1e9
                if gaps.min() >= cfg.min_spawn_separation:
                    break
            else:
                xy = centre[j] + self.offsets * max(1.0, cfg.min_spawn_separation)
            poses[j, :, :2] = xy
        poses[..., 2] = self._rng.uniform(-np.pi, np.pi, (k, n))
        angle = self._rng.uniform(-np.pi, np.pi, k)
        distance = self._rng.uniform(*cfg.target_distance, k)
        targets = centre + distance[:, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
        return poses, targets

    def _reset_ids(self, ids: np.ndarray, options: dict | None = None) -> None:
        if len(ids) == 0:
            return
        poses, targets = self._spawn(len(ids))
        if options:
            unknown = set(options) - {"poses", "targets"}
            if unknown:
                raise ValueError(
                    f"unknown reset options {sorted(unknown)}; accepted: poses, targets"
                )
            if "poses" in options:
                poses = np.asarray(options["poses"], dtype=float).reshape(poses.shape)
            if "targets" in options:
                targets = np.asarray(options["targets"], dtype=float).reshape(targets.shape)
        self.sim.reset(ids, poses)
        self.targets[ids] = targets
        self._prev_action[ids] = 0.0
        self._steps[ids] = 0
        self._return[ids] = 0.0
        self._prev_goal_distance[ids] = self._goal_distance()[ids].mean(-1)

    # --- features ----------------------------------------------------------------------

    def _goal_distance(self) -> np.ndarray:
        """[num_envs, N] distance of each robot to its own goal."""
        goals = self.targets[:, None, :] + self.offsets
        return np.linalg.norm(self.sim.states()[..., :2] - goals, axis=-1)

    def state(self) -> np.ndarray:
        """Joint states [num_envs, joint_state_dim] (float32)."""
        return self._of_robots(joint_state)

    def team_state(self) -> np.ndarray:
        """Team states [num_envs, N, TEAM_FEATURES] (float32), the set critic's input."""
        return self._of_robots(team_state)

    def _of_robots(self, features) -> np.ndarray:
        """features(positions, velocities, targets, offsets) of the robots now, as float32."""
        s = self.sim.states()
        with torch.no_grad():
            out = features(
                torch.from_numpy(s[..., :2]),
                torch.from_numpy(s[..., 3:5]),
                torch.from_numpy(self.targets),
                torch.from_numpy(self.offsets),
            )
        return out.numpy().astype(np.float32)

    def _nearest(self) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest others of each robot, nearest first: (p_j - p_i, (v_j - v_i) /
        SPEED_SCALE) [num_envs, N, 4 k] and presence flags [num_envs, N, k] (0 past N - 1)."""
        k, n = self.config.neighbours, self.n_agents
        s = self.sim.states()
        xy, v = s[..., :2], s[..., 3:5]
        offset = xy[:, None, :, :] - xy[:, :, None, :]  # [M, i, j, 2]
        distance = np.linalg.norm(offset, axis=-1) + np.diag(np.full(n, np.inf))
        order = np.argsort(distance, axis=-1)[..., : min(k, n - 1)]  # [M, N, k']
        rel_v = (v[:, None, :, :] - v[:, :, None, :]) / SPEED_SCALE
        found = [np.take_along_axis(a, order[..., None], axis=2) for a in (offset, rel_v)]
        pairs = np.zeros((self.num_envs, n, k, 4))
        pairs[:, :, : order.shape[-1]] = np.concatenate(found, axis=-1)
        flags = np.zeros((self.num_envs, n, k))
        flags[:, :, : order.shape[-1]] = 1.0
        return pairs.reshape(self.num_envs, n, 4 * k), flags

    def _observe(self) -> np.ndarray:
        yaw = self.sim.states()[..., 2]
        if self.config.neighbours is None:
            blocks = self.state().reshape(self.num_envs, self.n_agents, -1).astype(float)
            parts = [_rotate_pairs(blocks, yaw)]
        else:
            own = self.team_state()[..., :6].astype(float)
            pairs, flags = self._nearest()
            parts = [_rotate_pairs(np.concatenate([own, pairs], axis=-1), yaw), flags]
        obs = np.concatenate([*parts, self._prev_action], axis=-1)
        return np.clip(obs, -_OBS_BOUND, _OBS_BOUND).astype(np.float32)

    # --- dynamics ----------------------------------------------------------------------

    def _advance(self, actions: np.ndarray):
        """One step without resetting: obs, team reward [M], terminated [M], truncated [M]."""
        cfg = self.config
        actions = np.clip(np.asarray(actions, dtype=float), -1, 1).reshape(self._prev_action.shape)
        self.sim.step(actions)
        self._prev_action[:] = actions
        self._steps += 1
        xy = self.sim.states()[..., :2]
        centroid = xy.mean(axis=1, keepdims=True)
        formation_error = np.linalg.norm(xy - centroid - self.offsets, axis=-1).mean(-1)
        goal_distance = self._goal_distance()
        gaps = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
        close_pairs = (np.triu(gaps < cfg.proximity_radius, k=1)).sum(axis=(1, 2))
        success = (goal_distance < cfg.goal_radius).all(axis=-1)
        mean_goal_distance = goal_distance.mean(-1)
        reward = (
            -cfg.formation_weight * formation_error
            + cfg.progress_weight * (self._prev_goal_distance - mean_goal_distance)
            - cfg.proximity_weight * close_pairs
            - cfg.step_cost
            + cfg.success_bonus * success
        )
        self._prev_goal_distance = mean_goal_distance
        self._return += reward
        truncated = (self._steps >= cfg.max_steps) & ~success
        self.last_formation_error = formation_error
        self.last_goal_distance = goal_distance
        return self._observe(), reward, success, truncated

    def step(self, actions: np.ndarray):
        """actions [M, N, 2] -> obs, state, reward [M], terminated [M], truncated [M], info."""
        obs, reward, terminated, truncated = self._advance(actions)
        state = self.state()
        mask = terminated | truncated
        infos: dict = {}
        if mask.any():
            infos = {
                "final_obs": obs.copy(),
                "final_state": state.copy(),
                "final_team_state": self.team_state(),
                "_final_obs": mask,
                "episode_return": self._return.copy(),
                "episode_length": self._steps.copy(),
                "success": terminated.copy(),
                "final_formation_error": self.last_formation_error.copy(),
                "final_goal_distance": self.last_goal_distance.copy(),
                "_episode": mask,
            }
            self._reset_ids(np.flatnonzero(mask))
            obs, state = self._observe(), self.state()
        self.last_info = infos
        return obs, state, reward, terminated, truncated, infos


class FormationEnv(ParallelEnv):
    """PettingZoo ParallelEnv over one copy of FormationVecEnv."""

    metadata = {"name": "formation_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, config: FormationConfig | None = None, render_mode=None, **overrides):
        config = single_threaded(_config(config, overrides))
        self._vec = FormationVecEnv(1, config)
        self.config = self._vec.config
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(config.n_agents)]
        self.agents: list[str] = []
        self.state_space = self._vec.state_space
        self._observation_spaces = {
            a: self._vec.single_observation_space for a in self.possible_agents
        }
        self._action_spaces = {a: self._vec.single_action_space for a in self.possible_agents}

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Box:
        return self._action_spaces[agent]

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """options may fix "poses" [N, 3] = (x, y, yaw) and "target" [2]; other keys are
        ignored, as the PettingZoo API expects."""
        if seed is not None or not hasattr(self, "_seeded"):
            self._vec._rng = np.random.default_rng(seed)
            self._seeded = True
        options = options or {}
        opts = {"poses": options["poses"]} if "poses" in options else {}
        if "target" in options:
            opts["targets"] = options["target"]
        self._vec._reset_ids(np.arange(1), opts)
        self.agents = list(self.possible_agents)
        return self._split(self._vec._observe()[0]), {a: {} for a in self.agents}

    def step(self, actions: dict):
        stacked = np.stack(
            [np.asarray(actions.get(a, np.zeros(2)), dtype=float) for a in self.possible_agents]
        )
        obs, reward, terminated, truncated = self._vec._advance(stacked[None])
        agents = self.agents
        result = (
            self._split(obs[0]),
            {a: float(reward[0]) for a in agents},
            {a: bool(terminated[0]) for a in agents},
            {a: bool(truncated[0]) for a in agents},
            {a: {} for a in agents},
        )
        if terminated[0] or truncated[0]:
            self.agents = []
        return result

    def _split(self, obs: np.ndarray) -> dict:
        return {a: obs[i] for i, a in enumerate(self.possible_agents) if a in self.agents}

    def state(self) -> np.ndarray:
        return self._vec.state()[0]

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass
