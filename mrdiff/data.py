"""The trajectory dataset: rollouts of the trained maze policy in the long-format table.

Schema (DESIGN section 3), one row per trajectory and timestep:
traj_id int32, t int16, x y yaw vx vy float32, start_x start_y goal_x goal_y float32.
Every trajectory has exactly `horizon` rows: t = 0 is the start state, and an episode that
reaches the goal early is held at its final position (velocity 0) for the remaining rows.
Episodes that do not reach the goal within horizon - 1 steps are dropped and counted.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow as pa
import torch

from mrdiff.envs.maze_nav import MazeNavVecEnv
from mrdiff.maze import Maze, load_maze
from mrdiff.rl.maze_policy import policy_from_state
from mrdiff.rl.ppo import LogFn

__all__ = [
    "TrajectoryConfig",
    "TRAJECTORY_SCHEMA",
    "collect_trajectories",
    "trajectory_problems",
    "STATE_COLUMNS",
]

STATE_COLUMNS = ("x", "y", "yaw", "vx", "vy")
TRAJECTORY_SCHEMA = pa.schema(
    [("traj_id", pa.int32()), ("t", pa.int16())]
    + [(c, pa.float32()) for c in STATE_COLUMNS]
    + [(c, pa.float32()) for c in ("start_x", "start_y", "goal_x", "goal_y")]
)


@dataclass(frozen=True)
class TrajectoryConfig:
    """The trajectories stage."""

    n_trajectories: int = 2_800
    """Successful trajectories to keep (the paper's 2,800)."""
    horizon: int = 176
    """States per trajectory, H."""
    batch: int = 256
    """Episodes rolled out together."""
    corner_share: float = 0.25
    """Share of episodes between the scenario's corner rooms (either direction), so that
    long lower-left <-> upper-right routes are well represented; the rest are drawn over
    the whole maze."""
    corners: tuple[tuple[float, float], tuple[float, float]] = ((-11.0, -11.0), (11.0, 11.0))
    """Centres of the two corner regions (m)."""
    corner_radius: float = 2.5
    """Starts and goals of corner episodes lie within this distance of a corner centre (m)."""
    max_failure_share: float = 0.5
    """Give up with an error once more than this share of at least 2 batches failed: the
    policy is not good enough to make the dataset."""
    stochastic: bool = True
    """Sample actions from the policy (diverse data) rather than take its mean."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_trajectories < 1 or self.batch < 1:
            raise ValueError("n_trajectories and batch must be >= 1")
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2, got {self.horizon}")
        if not 0.0 <= self.corner_share <= 1.0:
            raise ValueError(f"corner_share must be in [0, 1], got {self.corner_share}")


def _corner_points(maze: Maze, rng, centre, n: int, radius: float, clearance: float):
    out = np.empty((0, 2))
    while len(out) < n:
        cand = np.asarray(centre) + rng.uniform(-radius, radius, (4 * n + 8, 2))
        inside = np.linalg.norm(cand - centre, axis=1) <= radius
        out = np.concatenate([out, cand[inside & (maze.sdf(cand) >= clearance)]])
    return out[:n]


def _sample_pairs(vec: MazeNavVecEnv, config: TrajectoryConfig, rng, n: int):
    env, maze = vec.config, vec.maze
    n_corner = int(rng.binomial(n, config.corner_share))
    starts, goals = env.sample_pairs(maze, n - n_corner, rng)
    if n_corner:
        a, b = (np.asarray(c, dtype=float) for c in config.corners)
        forward = rng.random(n_corner) < 0.5
        pa_ = _corner_points(maze, rng, a, n_corner, config.corner_radius, env.clearance)
        pb_ = _corner_points(maze, rng, b, n_corner, config.corner_radius, env.clearance)
        cs = np.where(forward[:, None], pa_, pb_)
        cg = np.where(forward[:, None], pb_, pa_)
        starts, goals = np.concatenate([starts, cs]), np.concatenate([goals, cg])
    return starts, goals


def _route_lengths(maze: Maze, starts, goals, env) -> np.ndarray:
    return np.array(
        [
            maze.geodesic(
                g, resolution=env.geodesic_resolution, clearance=env.clearance
            ).distance_at(s)
            for s, g in zip(starts, goals, strict=True)
        ]
    )


def collect_trajectories(
    policy: dict, config: TrajectoryConfig, log: LogFn | None = None
) -> tuple[pd.DataFrame, dict]:
    """Roll the stored policy out until n_trajectories episodes reached their goal.

    Returns the long-format table and stats: attempted, kept, failure_share, route lengths.
    """
    agent, policy_config = policy_from_state(policy)
    env_config = dataclasses.replace(policy_config.env, max_steps=config.horizon - 1)
    vec = MazeNavVecEnv(config.batch, env_config)
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    kept_states, kept_pairs, routes = [], [], []
    attempted = 0
    while sum(len(s) for s in kept_states) < config.n_trajectories:
        starts, goals = _sample_pairs(vec, config, rng, config.batch)
        states, reached = _rollout(vec, agent, starts, goals, config, rng)
        attempted += config.batch
        kept_states.append(states[reached])
        kept_pairs.append(np.concatenate([starts, goals], axis=1)[reached])
        routes.append(_route_lengths(vec.maze, starts[reached], goals[reached], env_config))
        kept = sum(len(s) for s in kept_states)
        if log:
            log(attempted, {"kept": kept, "failure_share": 1 - kept / attempted})
        if attempted >= 2 * config.batch and 1 - kept / attempted > config.max_failure_share:
            raise ValueError(
                f"the policy reached only {kept} of {attempted} goals (failure share "
                f"{1 - kept / attempted:.2f} > max_failure_share {config.max_failure_share}); "
                "train single_agent_policy longer or raise max_failure_share"
            )
    states = np.concatenate(kept_states)[: config.n_trajectories]
    pairs = np.concatenate(kept_pairs)[: config.n_trajectories]
    route = np.concatenate(routes)[: config.n_trajectories]
    kept = sum(len(s) for s in kept_states)
    stats = {
        "attempted": attempted,
        "reached": kept,
        "kept": len(states),
        "failure_share": 1.0 - kept / attempted,
        "route_lengths": route,
    }
    return to_table(states, pairs), stats


def _rollout(vec, agent, starts, goals, config: TrajectoryConfig, rng):
    """States [n, H, 5] of one episode per pair, held at the final state once it ends."""
    n, horizon = len(starts), config.horizon
    yaws = rng.uniform(-np.pi, np.pi, n)
    obs, _ = vec.reset(
        seed=int(rng.integers(2**31)), options={"starts": starts, "goals": goals, "yaws": yaws}
    )
    states = np.zeros((n, horizon, 5))
    states[:, 0] = vec.sim.states()[:, 0]
    finished = np.zeros(n, dtype=bool)
    reached = np.zeros(n, dtype=bool)
    for t in range(1, horizon):
        with torch.no_grad():
            action = agent.act(torch.as_tensor(obs), deterministic=not config.stochastic)
        obs, _, terminated, truncated, info = vec.step(action.numpy())
        now = info["final_state"] if info else vec.sim.states()[:, 0]
        live = ~finished
        states[live, t] = now[live]
        states[finished, t, :3] = states[finished, t - 1, :3]  # held at the goal, at rest
        reached |= terminated & live
        finished |= (terminated | truncated) & live
    return states, reached


def to_table(states: np.ndarray, pairs: np.ndarray) -> pd.DataFrame:
    """Long-format table from states [n, H, 5] and (start, goal) pairs [n, 4]."""
    n, horizon, _ = states.shape
    columns = {
        "traj_id": np.repeat(np.arange(n, dtype=np.int32), horizon),
        "t": np.tile(np.arange(horizon, dtype=np.int16), n),
    }
    for k, name in enumerate(STATE_COLUMNS):
        columns[name] = states[:, :, k].reshape(-1).astype(np.float32)
    for k, name in enumerate(("start_x", "start_y", "goal_x", "goal_y")):
        columns[name] = np.repeat(pairs[:, k], horizon).astype(np.float32)
    return pd.DataFrame(columns)


def trajectory_problems(
    table: pd.DataFrame, maze: Maze | str, *, horizon: int, goal_radius: float
) -> list[str]:
    """What is wrong with a trajectory table, as readable lines (empty when it is valid)."""
    maze = load_maze(maze) if isinstance(maze, str) else maze
    problems = []
    expected = {f.name: f.type for f in TRAJECTORY_SCHEMA}
    actual = pa.Schema.from_pandas(table, preserve_index=False)
    for name, kind in expected.items():
        if name not in actual.names:
            problems.append(f"column {name!r} is missing")
        elif actual.field(name).type != kind:
            problems.append(f"column {name!r} is {actual.field(name).type}, expected {kind}")
    if problems:
        return problems
    counts = table.groupby("traj_id").size()
    wrong = counts[counts != horizon]
    if len(wrong):
        problems.append(
            f"{len(wrong)} trajectories do not have {horizon} rows, e.g. traj_id "
            f"{wrong.index[0]} has {wrong.iloc[0]}"
        )
    nan_rows = table[list(expected)].isna().any(axis=1)
    if nan_rows.any():
        problems.append(
            f"{int(nan_rows.sum())} rows hold NaN, e.g. traj_id {table.traj_id[nan_rows].iloc[0]}"
        )
        return problems
    xy = table[["x", "y"]].to_numpy(dtype=float)
    x0, y0, x1, y1 = maze.arena
    outside = (xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1)
    if outside.any():
        problems.append(f"{int(outside.sum())} states lie outside the arena {maze.arena}")
    in_wall = maze.sdf(xy) < 0
    if in_wall.any():
        first = table[in_wall].iloc[0]
        problems.append(
            f"{int(in_wall.sum())} states lie inside a wall, e.g. traj_id {first.traj_id} "
            f"t {first.t} at ({first.x:.2f}, {first.y:.2f})"
        )
    last = table[table.t == table.t.max()]
    miss = np.hypot(last.x - last.goal_x, last.y - last.goal_y) > goal_radius + 1e-4
    if miss.any():
        problems.append(
            f"{int(miss.sum())} trajectories do not end within {goal_radius} m "
            f"of their goal, e.g. traj_id {last.traj_id[miss].iloc[0]}"
        )
    return problems
