"""Tracking a plan with the trained single-agent policy against pure pursuit.

The maze policy (single_agent_policy) was trained to reach a goal along the geodesic route;
to follow a plan it is given the plan instead: its "goal" is a carrot, the plan's state
`--carrot` steps ahead of now (or the plan's last state, `--carrot 0`), its look-ahead
waypoint the plan's point `lookahead` metres along the plan from the car, its geodesic
distance the distance along the plan to the carrot. Every car drives alone in the maze (no
other car), so only the tracker differs; pure pursuit runs on the same plans through
`mrdiff.evaluation.execution.execute_plans`. Prints mean / max tracking error and goal reach per
tracker and one JSON line.

Run (after the pipeline made a single_agent_policy in $DAGSTER_HOME):
    .venv/bin/python -m benchmarks.studies.execution_policy [--store] [--carrot 8]
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch

from benchmarks.common import argument_parser, route_plans, solo, stored
from mrdiff.envs.maze_nav import DISTANCE_SCALE, GOAL_SCALE, OBS_BOUND, to_robot_frame
from mrdiff.evaluation.execution import ExecutionConfig, execute_plans
from mrdiff.maze import load_maze
from mrdiff.rl.maze_policy import policy_from_state
from mrdiff.sim.batch import BatchSim
from mrdiff.sim.follow import plan_headings
from mrdiff.sim.worlds import maze_world


def along(paths: np.ndarray) -> np.ndarray:
    """[B, H] arc length of each plan at each state."""
    steps = np.linalg.norm(np.diff(paths, axis=1), axis=-1)
    return np.concatenate([np.zeros((len(paths), 1)), np.cumsum(steps, axis=1)], axis=1)


def at_length(paths: np.ndarray, lengths: np.ndarray, s: np.ndarray) -> np.ndarray:
    """[B, 2] points of each plan at arc length s [B] (clipped to the plan)."""
    return np.stack(
        [
            [np.interp(si, li, p[:, k]) for p, li, si in zip(paths, lengths, s, strict=True)]
            for k in (0, 1)
        ],
        axis=-1,
    )


def drive_with_policy(plans_xy: np.ndarray, maze_name: str, carrot: int) -> np.ndarray:
    """Executed positions [B, H, 2] of B cars, each alone in its own world, policy-driven."""
    agent, config = policy_from_state(stored("single_agent_policy"))
    env = config.env
    maze = load_maze(maze_name)
    count, horizon = plans_xy.shape[:2]
    sim = BatchSim(maze_world(maze, 1, env.sim), count, 1, env.sim)
    sim.reset(
        np.arange(count),
        np.concatenate([plans_xy[:, :1], plan_headings(plans_xy)[:, None, None]], -1),
    )
    angles = np.linspace(0, 2 * np.pi, env.n_rays, endpoint=False)
    lengths = along(plans_xy)
    previous = np.zeros((count, 2))
    executed = [sim.states()[:, 0, :2].copy()]
    rows = np.arange(count)
    for k in range(horizon - 1):
        state = sim.states()[:, 0]
        position, yaw, velocity = state[:, :2], state[:, 2], state[:, 3:5]
        target = horizon - 1 if carrot == 0 else min(k + carrot, horizon - 1)
        goal = plans_xy[:, target]
        # The car's place on its plan: the nearest state up to the carrot.
        nearest = np.linalg.norm(plans_xy[:, : target + 1] - position[:, None], axis=-1).argmin(1)
        s_car = lengths[rows, nearest]
        waypoint = at_length(
            plans_xy, lengths, np.minimum(s_car + env.lookahead, lengths[:, target])
        )
        obs = np.concatenate(
            [
                to_robot_frame(goal - position, yaw) / GOAL_SCALE,
                to_robot_frame(velocity, yaw) / sim.geometry.top_speed,
                maze.raycast(position, yaw[:, None] + angles, env.ray_range) / env.ray_range,
                to_robot_frame(waypoint - position, yaw) / env.lookahead,
                (lengths[:, target] - s_car)[:, None] / DISTANCE_SCALE,
                previous,
            ],
            axis=1,
        )
        obs = np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)
        with torch.no_grad():
            actions = agent.act(torch.from_numpy(obs), deterministic=True).numpy().astype(float)
        previous = np.clip(actions, -1, 1)
        sim.step(previous[:, None])
        executed.append(sim.states()[:, 0, :2].copy())
    return np.stack(executed, axis=1)


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--store", action="store_true", help="latest guided_plans of DAGSTER_HOME")
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--carrot", type=int, default=8, help="steps ahead; 0: the plan's end")
    args = parser.parse_args()
    plans = solo(stored("guided_plans") if args.store else route_plans(args.scenario, repeats=1))
    plans = plans[plans.method == plans.method.iloc[0]]
    ordered = plans.sort_values(["scenario", "method", "repeat", "agent", "t"])
    horizon = ordered.t.nunique()
    xy = ordered[["x", "y"]].to_numpy(float).reshape(-1, horizon, 2)
    goals = ordered[ordered.t == 0][["goal_x", "goal_y"]].to_numpy(float)
    results = {}
    begin = time.perf_counter()
    pursuit = execute_plans(plans, ExecutionConfig()).sort_values(["scenario", "agent", "t"])
    seconds = time.perf_counter() - begin
    pursued = pursuit[["x", "y"]].to_numpy(float).reshape(-1, horizon, 2)
    begin = time.perf_counter()
    policy = drive_with_policy(xy, ordered.maze.iloc[0], args.carrot)
    policy_seconds = time.perf_counter() - begin
    for name, executed, wall in (
        ("pure_pursuit", pursued, seconds),
        ("policy", policy, policy_seconds),
    ):
        error = np.linalg.norm(executed - xy, axis=-1)
        results[name] = {
            "tracking_error_mean_m": float(error.mean()),
            "tracking_error_max_m": float(error.max()),
            "goal_reach_pct": float(
                100 * (np.linalg.norm(executed[:, -1] - goals, axis=-1) < 0.5).mean()
            ),
            "seconds": wall,
        }
        print(f"{name:13s} " + "  ".join(f"{k} {v:.3f}" for k, v in results[name].items()))
    print(json.dumps({"plans": len(xy), "carrot": args.carrot, **results}))


if __name__ == "__main__":
    main()
