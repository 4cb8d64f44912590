"""Maze navigation for one car: a batched vector env and the Gymnasium env on top of it.

## Description
A car drives from a sampled start to a sampled goal through a maze (`mrdiff/MazeNav-v0`).

## Action space
Box(-1, 1, (2,)): (throttle, steering), mapped onto the wheel-speed and steering servos'
`actuator_ctrlrange` (mrdiff/sim/car.py). Positive steering turns counter-clockwise.

## Observation space
Box of `obs_dim` float32, all vectors in the robot frame:
  goal - position, / 10 m                           2
  velocity (forward, lateral), / top speed          2
  lidar ranges to walls, / ray_range (n_rays rays)  n_rays
  look-ahead waypoint on the geodesic route, / lookahead   2
  geodesic distance to the goal, / 50 m             1
  previous action                                   2

## Rewards
  progress_weight * (drop in geodesic distance this step, metres)
  - step_cost
  - wall_weight * max(0, wall_margin - sdf) / wall_margin     (sdf of the car centre)
  + success_bonus on reaching the goal

## Episode end
Terminates when the car centre is within goal_radius of the goal; truncates after
max_steps steps. The vector env resets finished copies in the same step and reports the
last observation in `info["final_obs"]` and car state (x, y, yaw, vx, vy) in
`info["final_state"]` (mask `info["_final_obs"]`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from mrdiff.bounds import Count, NonNegative, NonNegativeInt, Positive
from mrdiff.envs.common import single_threaded, with_overrides
from mrdiff.maze import Maze, load_maze
from mrdiff.sim.batch import BatchSim
from mrdiff.sim.car import ROBOT_RADIUS, SimConfig
from mrdiff.sim.worlds import maze_world

__all__ = [
    "MazeNavConfig",
    "MazeNavVecEnv",
    "MazeNavEnv",
    "GOAL_SCALE",
    "DISTANCE_SCALE",
    "OBS_BOUND",
    "to_robot_frame",
]

GOAL_SCALE, DISTANCE_SCALE = 10.0, 50.0
OBS_BOUND = 100.0  # far beyond any feature's range; finite so that checkers can sample it


@dataclass(frozen=True)
class MazeNavConfig:
    """Everything that defines the maze navigation task."""

    maze: str = "paper"
    """Shipped maze name or path of a maze YAML file."""
    n_rays: Count = 16
    """Lidar rays, evenly spaced around the car."""
    ray_range: Positive = 6.0
    """Lidar range (m)."""
    lookahead: Positive = 2.0
    """Distance along the geodesic route to the waypoint in the observation (m)."""
    goal_radius: Positive = 0.5
    """The episode succeeds when the car centre is this close to the goal (m)."""
    max_steps: Count = 176
    """Step limit; the paper's horizon H."""
    clearance: NonNegative = ROBOT_RADIUS + 0.15
    """Minimum wall distance of sampled starts and goals (m)."""
    min_route: NonNegative = 2.0
    """Shortest geodesic route between a sampled start and goal (m)."""
    max_route: Positive = 45.0
    """Longest route (m), so that the route fits max_steps at a plausible speed."""
    goal_pool: Count = 512
    """Goals are drawn from this many fixed free points, whose distance fields are cached."""
    pool_seed: NonNegativeInt = 0
    """Seed of the goal pool (not of the episodes)."""
    geodesic_resolution: Positive = 0.25
    """Cell size of the geodesic distance grid (m)."""
    progress_weight: NonNegative = 1.0
    """Reward per metre of geodesic progress."""
    step_cost: NonNegative = 0.01
    """Reward subtracted every step."""
    wall_weight: NonNegative = 0.1
    """Penalty at zero clearance, falling linearly to 0 at wall_margin."""
    wall_margin: NonNegative = 0.45
    """Distance from a wall below which the proximity penalty starts (m)."""
    success_bonus: NonNegative = 10.0
    """Reward on reaching the goal."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Physics and control timing."""

    def __post_init__(self) -> None:
        for name in ("n_rays", "max_steps", "goal_pool"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("ray_range", "lookahead", "goal_radius", "geodesic_resolution"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.min_route < self.max_route:
            raise ValueError(
                f"need 0 <= min_route < max_route, got {self.min_route}, {self.max_route}"
            )

    @property
    def obs_dim(self) -> int:
        return 9 + self.n_rays

    def sample_pairs(self, maze: Maze, n: int, rng: np.random.Generator, *, goals=None):
        """n start/goal pairs of this task (clearance, route bounds) in `maze`."""
        return maze.sample_start_goal(
            n,
            rng,
            clearance=self.clearance,
            min_route=self.min_route,
            max_route=self.max_route,
            goals=goals,
            resolution=self.geodesic_resolution,
        )


def _config(config: MazeNavConfig | None, overrides: dict) -> MazeNavConfig:
    return with_overrides(MazeNavConfig, config, overrides, what="MazeNav")


def to_robot_frame(vectors: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate world vectors [M, 2] by -yaw [M]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack(
        [c * vectors[:, 0] + s * vectors[:, 1], -s * vectors[:, 0] + c * vectors[:, 1]], -1
    )


class MazeNavVecEnv(VectorEnv):
    """num_envs maze-navigation episodes stepped together on one batched simulator."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, config: MazeNavConfig | None = None, **overrides):
        self.config = cfg = _config(config, overrides)
        self.maze: Maze = load_maze(cfg.maze)
        self.num_envs = num_envs
        self.sim = BatchSim(maze_world(self.maze, 1, cfg.sim), num_envs, 1, cfg.sim)
        self.single_observation_space = gym.spaces.Box(
            -OBS_BOUND, OBS_BOUND, (cfg.obs_dim,), np.float32
        )
        low, high = np.full(2, -1.0, np.float32), np.full(2, 1.0, np.float32)
        self.single_action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self.goal_pool = self.maze.sample_free_points(
            cfg.goal_pool, np.random.default_rng(cfg.pool_seed), clearance=cfg.clearance
        )
        n_cells = int(np.prod(self.maze.grid_shape(cfg.geodesic_resolution)))
        self._distance_table = np.zeros((num_envs, n_cells))
        self._waypoint_table = np.zeros((num_envs, n_cells), dtype=np.int64)
        self._field = [None] * num_envs  # the geodesic field of each copy's goal
        # Fields differ in their tables only; the grid (cells, nearest free cell) is shared.
        self._grid = self.maze.geodesic(
            self.goal_pool[0], resolution=cfg.geodesic_resolution, clearance=cfg.clearance
        )
        self.goals = np.zeros((num_envs, 2))
        self.starts = np.zeros((num_envs, 2))
        self._ray_angles = np.linspace(0, 2 * np.pi, cfg.n_rays, endpoint=False)
        self._prev_action = np.zeros((num_envs, 2))
        self._prev_distance = np.zeros(num_envs)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._return = np.zeros(num_envs)
        self._rng = np.random.default_rng()

    # --- episode bookkeeping -----------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every copy. options may fix "starts", "goals" [num_envs, 2], "yaws" [num_envs]."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._reset_ids(np.arange(self.num_envs), options or {})
        return self._observe(), {}

    def _reset_ids(self, ids: np.ndarray, options: dict) -> None:
        cfg, k = self.config, len(ids)
        if "goals" in options or "starts" in options:
            if not ("goals" in options and "starts" in options):
                raise ValueError("options must give both a start and a goal, or neither")
            starts = np.asarray(options["starts"], dtype=float).reshape(k, 2)
            goals = np.asarray(options["goals"], dtype=float).reshape(k, 2)
            for name, pts in (("start", starts), ("goal", goals)):
                bad = np.flatnonzero(self.maze.sdf(pts) < ROBOT_RADIUS)
                if len(bad):
                    raise ValueError(
                        f"{name} {pts[bad[0]].tolist()} is within the robot radius "
                        f"{ROBOT_RADIUS} m of a wall in maze {self.maze.name!r}"
                    )
        else:
            starts, goals = cfg.sample_pairs(self.maze, k, self._rng, goals=self.goal_pool)
        yaws = np.asarray(options.get("yaws", self._rng.uniform(-np.pi, np.pi, k))).reshape(k)
        for i, goal in zip(ids, goals, strict=True):
            field = self.maze.geodesic(
                goal, resolution=cfg.geodesic_resolution, clearance=cfg.clearance
            )
            self._field[i] = field
            self._distance_table[i] = field.distance.ravel()
            self._waypoint_table[i] = field.lookahead_table(cfg.lookahead)
        self.starts[ids], self.goals[ids] = starts, goals
        self.sim.reset(ids, np.concatenate([starts, yaws[:, None]], axis=1)[:, None, :])
        self._prev_action[ids] = 0.0
        self._steps[ids] = 0
        self._return[ids] = 0.0
        self._prev_distance[ids] = self._geodesic_distance(starts, ids)

    def _geodesic_distance(self, points: np.ndarray, ids: np.ndarray) -> np.ndarray:
        flat = self._grid.flat_index(points)
        return self._grid.interpolate(self._distance_table[ids, flat], points, flat)

    # --- dynamics ----------------------------------------------------------------------

    def _advance(self, actions: np.ndarray):
        """One control step of every copy, without resetting: obs, reward, terminated, truncated."""
        cfg = self.config
        actions = np.clip(np.asarray(actions, dtype=float).reshape(self.num_envs, 2), -1, 1)
        self.sim.step(actions[:, None, :])
        self._prev_action[:] = actions
        self._steps += 1
        position = self.sim.states()[:, 0, :2]
        distance = self._geodesic_distance(position, np.arange(self.num_envs))
        reached = np.linalg.norm(position - self.goals, axis=-1) < cfg.goal_radius
        clearance = self.maze.sdf(position)
        reward = (
            cfg.progress_weight * (self._prev_distance - distance)
            - cfg.step_cost
            - cfg.wall_weight * np.clip(cfg.wall_margin - clearance, 0, None) / cfg.wall_margin
            + cfg.success_bonus * reached
        )
        self._prev_distance = distance
        self._return += reward
        truncated = (self._steps >= cfg.max_steps) & ~reached
        return self._observe(), reward, reached, truncated

    def step(self, actions: np.ndarray):
        obs, reward, terminated, truncated = self._advance(actions)
        infos: dict = {}
        done = np.flatnonzero(terminated | truncated)
        if len(done):
            mask = terminated | truncated
            infos = {
                "final_obs": obs.copy(),
                "final_state": self.sim.states()[:, 0].copy(),
                "_final_obs": mask,
                "episode_return": self._return.copy(),
                "episode_length": self._steps.copy(),
                "success": terminated.copy(),
                "_episode": mask,
            }
            self._reset_ids(done, {})
            obs = self._observe()
        return obs, reward, terminated, truncated, infos

    def _observe(self) -> np.ndarray:
        cfg, n = self.config, self.num_envs
        state = self.sim.states()[:, 0]
        position, yaw, velocity = state[:, :2], state[:, 2], state[:, 3:5]
        ids = np.arange(n)
        flat = self._grid.flat_index(position)
        waypoint = self._grid.cell_centre(self._waypoint_table[ids, flat])
        ranges = self.maze.raycast(position, yaw[:, None] + self._ray_angles, cfg.ray_range)
        top_speed = self.sim.geometry.top_speed
        obs = np.concatenate(
            [
                to_robot_frame(self.goals - position, yaw) / GOAL_SCALE,
                to_robot_frame(velocity, yaw) / top_speed,
                ranges / cfg.ray_range,
                to_robot_frame(waypoint - position, yaw) / cfg.lookahead,
                self._geodesic_distance(position, ids)[:, None] / DISTANCE_SCALE,
                self._prev_action,
            ],
            axis=1,
        )
        return np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)

    def close_extras(self, **kwargs) -> None:
        self._field = [None] * self.num_envs


class MazeNavEnv(gym.Env):
    """The single-car Gymnasium env: one copy of `MazeNavVecEnv`, reset by the caller."""

    metadata = {"render_modes": []}

    def __init__(self, config: MazeNavConfig | None = None, render_mode=None, **overrides):
        config = single_threaded(_config(config, overrides))
        self._vec = MazeNavVecEnv(1, config)
        self.config, self.maze = self._vec.config, self._vec.maze
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self.render_mode = render_mode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """options may fix "start", "goal" [2] and "yaw"."""
        super().reset(seed=seed)
        self._vec._rng = self.np_random
        opts = {}
        if options:
            opts = {f"{k}s": np.asarray(v)[None] for k, v in options.items()}
        self._vec._reset_ids(np.arange(1), opts)
        return self._vec._observe()[0], self._info()

    def step(self, action):
        obs, reward, terminated, truncated = self._vec._advance(np.asarray(action)[None])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info()

    def _info(self) -> dict:
        state = self._vec.sim.states()[0, 0]
        return {
            "state": state,
            "goal": self._vec.goals[0].copy(),
            "start": self._vec.starts[0].copy(),
        }
