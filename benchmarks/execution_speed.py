"""Executing plans in MuJoCo: wall time and tracking of 3 methods x 10 repeats x 4 robots.

Plans: by default every robot of the scenario on its own shortest route (the maze's geodesic
route, smoothed), resampled evenly in arc length so that it spans the horizon and ends at
its goal at t = H-1 (the data contract of docs/architecture.md, "Contract: trajectories"),
the same joint plan for every method and repeat; `--store` takes the latest `guided_plans`
of $DAGSTER_HOME instead.
Each joint plan runs twice: as planned, all cars in one world (real car-car contacts), and
solo, each car alone in the maze, which isolates the follower's own error from collisions.
Prints a table per method and, last, one JSON line.

Run: .venv/bin/python benchmarks/execution_speed.py [--store] [--scenario paper]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pandas as pd

from mrdiff.execution import ExecutionConfig, execute_plans, execution_metrics
from mrdiff.maze import load_maze
from mrdiff.oracle import oracle_plans
from mrdiff.planning import load_scenario

H = 176
METHODS = ("baseline", "guided", "guided_clearance")


def route_plans(scenario_name: str, repeats: int) -> pd.DataFrame:
    scenario = load_scenario(scenario_name)
    maze = load_maze(scenario.maze)
    # Each robot on its smoothed shortest route, even in arc length: the oracle's "span".
    joint = oracle_plans(maze, scenario.starts(), scenario.goals(), horizon=H, timing="span")
    frames = [
        pd.DataFrame(
            {
                "scenario": scenario.name,
                "maze": scenario.maze,
                "method": method,
                "repeat": repeat,
                "agent": agent,
                "t": np.arange(H),
                "x": path[:, 0],
                "y": path[:, 1],
                "goal_x": path[-1, 0],
                "goal_y": path[-1, 1],
            }
        )
        for method in METHODS
        for repeat in range(repeats)
        for agent, path in enumerate(joint)
    ]
    return pd.concat(frames, ignore_index=True)


def store_plans() -> pd.DataFrame:
    import dagster as dg

    from pipeline.storage import load_latest

    with dg.DagsterInstance.get() as instance:
        return load_latest(instance, "guided_plans")


def solo(plans: pd.DataFrame) -> pd.DataFrame:
    """Every robot's plan as a joint plan of its own: one car per world."""
    alone = plans.copy()
    alone["scenario"] = alone.scenario + "/" + alone.agent.astype(str)
    alone["agent"] = 0
    return alone


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", action="store_true", help="latest guided_plans of DAGSTER_HOME")
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    plans = store_plans() if args.store else route_plans(args.scenario, args.repeats)
    config = ExecutionConfig()
    begin = time.perf_counter()
    executed = execute_plans(plans, config)
    seconds = time.perf_counter() - begin
    alone = execute_plans(solo(plans), config)
    metrics = execution_metrics(executed)
    cars = executed.groupby(["scenario", "method", "repeat"]).agent.nunique().sum()
    print(f"{len(metrics)} joint runs, {cars} cars, {H} states: executed in {seconds:.1f} s")
    columns = [
        "tracking_error_mean_m",
        "tracking_error_max_m",
        "goal_reach_pct",
        "car_contact_pct",
        "wall_contact_pct",
        "r_agent",
        "r_obs",
        "flipped_cars",
    ]
    table = metrics.groupby("method")[columns].mean()
    table["solo_tracking_mean_m"] = alone.groupby("method").tracking_error_m.mean()
    table["solo_tracking_max_m"] = alone.groupby("method").tracking_error_m.max()
    last = alone.sort_values("t").groupby(["scenario", "method", "repeat"]).tail(1)
    table["solo_goal_reach_pct"] = 100 * last.groupby("method").at_goal.mean()
    table["solo_wall_contact_pct"] = 100 * alone.groupby("method").wall_contact.mean()
    print(table.round(3).to_string())
    record = {
        "source": "store" if args.store else f"routes:{args.scenario}",
        "joint_runs": len(metrics),
        "cars": int(cars),
        "execution_seconds": seconds,
        "by_method": json.loads(table.to_json(orient="index")),
    }
    print(json.dumps(record))


if __name__ == "__main__":
    main()
