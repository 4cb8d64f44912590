"""Executing plans in MuJoCo: wall time and tracking of 3 methods x 10 repeats x 4 robots.

Plans: by default every robot of the scenario on its own shortest route (the maze's geodesic
route, smoothed), resampled evenly in arc length so that it spans the horizon and ends at
its goal at t = H-1 (the data contract of docs/architecture.md, "Contract: trajectories"),
the same joint plan for every method and repeat; `--store` takes the latest `guided_plans`
of $DAGSTER_HOME instead.
Each joint plan runs twice: as planned, all cars in one world (real car-car contacts), and
solo, each car alone in the maze, which isolates the follower's own error from collisions.
Prints a table per method and, last, one JSON line.

Run: .venv/bin/python -m benchmarks.performance.execution_speed [--store] [--scenario paper]
"""

from __future__ import annotations

import json
import time

from benchmarks.common import HORIZON, argument_parser, route_plans, solo, stored
from mrdiff.evaluation.execution import ExecutionConfig, execute_plans, execution_metrics


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--store", action="store_true", help="latest guided_plans of DAGSTER_HOME")
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    plans = stored("guided_plans") if args.store else route_plans(args.scenario, args.repeats)
    config = ExecutionConfig()
    begin = time.perf_counter()
    executed = execute_plans(plans, config)
    seconds = time.perf_counter() - begin
    alone = execute_plans(solo(plans), config)
    metrics = execution_metrics(executed)
    cars = executed.groupby(["scenario", "method", "repeat"]).agent.nunique().sum()
    print(f"{len(metrics)} joint runs, {cars} cars, {HORIZON} states: executed in {seconds:.1f} s")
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
