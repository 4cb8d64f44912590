"""The trajectory dataset: rollouts of the trained maze policy in the long-format table.

Schema (docs/architecture.md, "Contract: trajectories"), one row per trajectory and timestep:
traj_id int32, t int16, x y yaw vx vy float32, start_x start_y goal_x goal_y float32.
Every trajectory has exactly `horizon` rows and spans them: t = 0 is the start,
at rest, t = H-1 is exactly the goal, and the robot moves at every step in between. A
rollout is cut at arrival, its last gap to the goal closed at its last speed, and resampled
in time so that arrival lands on t = H-1 (`span_horizon`): the policy's own speed profile,
slowed uniformly, so no step grows beyond one the car drove. Velocities are the finite
differences of the resampled positions over the control period. Episodes that miss the goal,
or cannot span the horizon within the car's top speed, are dropped and counted.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import pandas as pd
import pyarrow as pa
import torch

from mrdiff.bounds import Count, Ge, NonNegative, NonNegativeInt, Share
from mrdiff.envs.maze_nav import MazeNavVecEnv
from mrdiff.evaluation.validity import swept_clearance
from mrdiff.maze import Maze, load_maze
from mrdiff.rl.maze_policy import policy_from_state
from mrdiff.rl.ppo import LogFn
from mrdiff.sim.car import ROBOT_RADIUS, SimConfig, car_geometry

__all__ = [
    "TrajectoryConfig",
    "TRAJECTORY_SCHEMA",
    "collect_trajectories",
    "trajectory_problems",
    "span_horizon",
    "arrival_steps",
    "STATE_COLUMNS",
]

STATE_COLUMNS = ("x", "y", "yaw", "vx", "vy")
TRAJECTORY_SCHEMA = pa.schema(
    [("traj_id", pa.int32()), ("t", pa.int16())]
    + [(c, pa.float32()) for c in STATE_COLUMNS]
    + [(c, pa.float32()) for c in ("start_x", "start_y", "goal_x", "goal_y")]
)

ENDPOINT_TOLERANCE = 1e-3
"""How far (m) the first and last states may be from the start and goal: float32 rounding."""
HELD_STEP = 1e-3
"""A step shorter than this (m) is a held (zero-motion) row."""


@dataclass(frozen=True)
class TrajectoryConfig:
    """The trajectories stage."""

    n_trajectories: Count = 2_800
    """Successful trajectories to keep (the paper's 2,800)."""
    horizon: Annotated[int, Ge(2)] = 176
    """States per trajectory, H."""
    batch: Count = 256
    """Episodes rolled out together."""
    corner_share: Share = 0.25
    """Share of episodes between the scenario's corner rooms (either direction), so that
    long lower-left <-> upper-right routes are well represented; the rest are drawn over
    the whole maze."""
    corners: tuple[tuple[float, float], tuple[float, float]] = ((-11.0, -11.0), (11.0, 11.0))
    """Centres of the two corner regions (m)."""
    corner_radius: NonNegative = 2.5
    """Starts and goals of corner episodes lie within this distance of a corner centre (m)."""
    max_failure_share: Share = 0.5
    """Give up with an error once more than this share of at least 2 batches failed: the
    policy is not good enough to make the dataset."""
    stochastic: bool = True
    """Sample actions from the policy (diverse data) rather than take its mean."""
    wall_safe_only: bool = False
    """Keep only episodes whose body clears every wall along every step, swept
    (`mrdiff.evaluation.validity`); False: every drivable one, some of which bring the body
    within its radius of a wall (docs/decisions.md, "Wall-safe single-robot plans")."""
    seed: NonNegativeInt = 0
    """Seed of the start/goal pairs and the actions."""

    @property
    def max_step(self) -> float:
        """The car's top speed times the control period: the longest drivable step (m)."""
        return car_geometry().top_speed * SimConfig().control_period

    def __post_init__(self) -> None:
        if self.n_trajectories < 1 or self.batch < 1:
            raise ValueError("n_trajectories and batch must be >= 1")
        if self.horizon < 3:
            raise ValueError(f"horizon must be >= 3, got {self.horizon}")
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

    Returns the long-format table and stats: attempted, reached, kept, failure_share,
    too_fast (reached, but could not span the horizon at a drivable speed), not_wall_safe
    (drivable, but left out by wall_safe_only), and per kept
    trajectory route_lengths (geodesic, m), path_lengths (m), mean_speeds (m/s) and
    rollout_arrivals (the step the policy arrived at before time-scaling).
    """
    agent, policy_config = policy_from_state(policy)
    env_config = dataclasses.replace(policy_config.env, max_steps=config.horizon - 1)
    vec = MazeNavVecEnv(config.batch, env_config)
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    period = SimConfig().control_period
    kept_states, kept_pairs, routes, arrivals = [], [], [], []
    attempted = reached_total = unsafe_total = 0
    while sum(len(s) for s in kept_states) < config.n_trajectories:
        starts, goals = _sample_pairs(vec, config, rng, config.batch)
        states, arrival = _rollout(vec, agent, starts, goals, config, rng)
        attempted += config.batch
        reached = np.flatnonzero(arrival >= 0)
        reached_total += len(reached)
        spanned = np.array(
            [
                span_horizon(
                    states[i, : arrival[i] + 1], starts[i], goals[i], config.horizon, period
                )
                for i in reached
            ]
        ).reshape(len(reached), config.horizon, 5)
        steps = np.linalg.norm(np.diff(spanned[..., :2], axis=1), axis=-1)
        drivable = steps.max(axis=1, initial=0.0) <= config.max_step
        if config.wall_safe_only:
            safe = swept_clearance(vec.maze, spanned[..., :2]) >= ROBOT_RADIUS
            unsafe_total += int((drivable & ~safe).sum())
            drivable &= safe
        ok = reached[drivable]
        kept_states.append(spanned[drivable])
        kept_pairs.append(np.concatenate([starts, goals], axis=1)[ok])
        routes.append(_route_lengths(vec.maze, starts[ok], goals[ok], env_config))
        arrivals.append(arrival[ok])
        kept = sum(len(s) for s in kept_states)
        if log:
            log(attempted, {"kept": kept, "failure_share": 1 - kept / attempted})
        if attempted >= 2 * config.batch and 1 - kept / attempted > config.max_failure_share:
            raise ValueError(
                f"the policy reached only {kept} of {attempted} goals (failure share "
                f"{1 - kept / attempted:.2f} > max_failure_share {config.max_failure_share}); "
                "train single_agent_policy longer or raise max_failure_share"
            )
    n = config.n_trajectories
    states = np.concatenate(kept_states)[:n]
    pairs = np.concatenate(kept_pairs)[:n]
    kept = sum(len(s) for s in kept_states)
    path = np.linalg.norm(np.diff(states[..., :2], axis=1), axis=-1).sum(axis=1)
    stats = {
        "attempted": attempted,
        "reached": reached_total,
        "too_fast": reached_total - kept - unsafe_total,
        "not_wall_safe": unsafe_total,
        "kept": len(states),
        "failure_share": 1.0 - kept / attempted,
        "route_lengths": np.concatenate(routes)[:n],
        "path_lengths": path,
        "mean_speeds": path / ((config.horizon - 1) * period),
        "rollout_arrivals": np.concatenate(arrivals)[:n],
    }
    return to_table(states, pairs), stats


def span_horizon(
    driven: np.ndarray, start: np.ndarray, goal: np.ndarray, horizon: int, control_period: float
) -> np.ndarray:
    """States [H, 5] spanning the horizon from the states [K, 5] an episode drove until it
    arrived (x, y, yaw first; row 0 at the start).

    The gap from the last driven position to the exact goal is closed at the last step's
    speed; the whole motion is then resampled at H evenly spaced times, so that t = 0 is
    exactly the start and t = H-1 exactly the goal. Slowing down uniformly keeps every step
    at most the longest one driven. Yaw is interpolated unwrapped; vx, vy
    are finite differences over the control period, 0 at the start (at rest).
    """
    xy = np.vstack([np.asarray(start, float), driven[1:, :2], np.asarray(goal, float)])
    yaw = np.unwrap(np.r_[driven[:, 2], driven[-1, 2]])
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=-1)
    # Duration of each segment in control steps: 1 each, the closing gap at the last speed
    # (the mean speed, when the car had stopped).
    last = steps[-2] if len(steps) > 1 else steps[-1]
    speed = last if last > HELD_STEP else max(steps.mean(), HELD_STEP)
    durations = np.r_[np.ones(len(steps) - 1), steps[-1] / speed]
    times = np.r_[0.0, np.cumsum(durations)]
    new_times = np.linspace(0.0, times[-1], horizon)
    out = np.zeros((horizon, 5))
    out[:, 0] = np.interp(new_times, times, xy[:, 0])
    out[:, 1] = np.interp(new_times, times, xy[:, 1])
    out[:, 2] = np.interp(new_times, times, yaw)
    out[0, :2], out[-1, :2] = start, goal
    out[1:, 3:5] = np.diff(out[:, :2], axis=0) / control_period
    return out


def _rollout(vec, agent, starts, goals, config: TrajectoryConfig, rng):
    """States [n, H, 5] of one episode per pair until it ended, and the arrival step [n]
    (the step whose state first lies within the goal radius; -1 where it never did)."""
    n, horizon = len(starts), config.horizon
    yaws = rng.uniform(-np.pi, np.pi, n)
    obs, _ = vec.reset(
        seed=int(rng.integers(2**31)), options={"starts": starts, "goals": goals, "yaws": yaws}
    )
    states = np.zeros((n, horizon, 5))
    states[:, 0] = vec.sim.states()[:, 0]
    finished = np.zeros(n, dtype=bool)
    arrival = np.full(n, -1)
    for t in range(1, horizon):
        with torch.no_grad():
            action = agent.act(torch.as_tensor(obs), deterministic=not config.stochastic)
        obs, _, terminated, truncated, info = vec.step(action.numpy())
        now = info["final_state"] if info else vec.sim.states()[:, 0]
        live = ~finished
        states[live, t] = now[live]
        arrival[terminated & live] = t
        finished |= (terminated | truncated) & live
        if finished.all():
            break
    return states, arrival


def _positions(table: pd.DataFrame, horizon: int):
    """Positions [n, H, 2], (start, goal) [n, 4] and traj_ids [n] of a table whose every
    trajectory has `horizon` rows."""
    ordered = table.sort_values(["traj_id", "t"])
    ids = ordered.traj_id.unique()
    xy = ordered[["x", "y"]].to_numpy(float).reshape(len(ids), horizon, 2)
    pairs = ordered[ordered.t == 0][["start_x", "start_y", "goal_x", "goal_y"]].to_numpy(float)
    return xy, pairs, ids


def arrival_steps(table: pd.DataFrame) -> np.ndarray:
    """Per trajectory, the first step whose state lies on the goal (within
    ENDPOINT_TOLERANCE); H-1 for every trajectory that spans the horizon."""
    xy, pairs, _ = _positions(table, int(table.t.max()) + 1)
    on_goal = np.linalg.norm(xy - pairs[:, None, 2:], axis=-1) <= ENDPOINT_TOLERANCE
    return np.where(on_goal.any(axis=1), on_goal.argmax(axis=1), -1)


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
    table: pd.DataFrame, maze: Maze | str, *, horizon: int, max_step: float
) -> list[str]:
    """What is wrong with a trajectory table, as readable lines (empty when it is valid).

    Beyond the schema, H rows, finite values, arena and walls: the first state is the start,
    the last exactly the goal, no trajectory ends on a held (zero-motion) step, and no step
    exceeds max_step (the car's top speed times the control period)."""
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
    if len(wrong):
        return problems
    xy, pairs, ids = _positions(table, horizon)
    for row, point, name in ((0, pairs[:, :2], "start"), (-1, pairs[:, 2:], "goal")):
        off = np.linalg.norm(xy[:, row] - point, axis=-1) > ENDPOINT_TOLERANCE
        if off.any():
            problems.append(
                f"{int(off.sum())} trajectories do not {'start' if row == 0 else 'end'} on "
                f"their {name} (within {ENDPOINT_TOLERANCE} m), e.g. traj_id {ids[off][0]}"
            )
    steps = np.linalg.norm(np.diff(xy, axis=1), axis=-1)
    held = steps[:, -1] < HELD_STEP
    if held.any():
        problems.append(
            f"{int(held.sum())} trajectories end on a held (zero-motion) tail: they reach the "
            f"goal before t = {horizon - 1}, e.g. traj_id {ids[held][0]}"
        )
    long = steps.max(axis=1) > max_step + 1e-4
    if long.any():
        worst = int(np.argmax(steps.max(axis=1)))
        problems.append(
            f"{int(long.sum())} trajectories have a step over {max_step:.3f} m (the car's top "
            f"speed times the control period), e.g. traj_id {ids[worst]}: "
            f"{steps[worst].max():.3f} m"
        )
    return problems
