"""The quick design check for a maze and scenario: the R_agent of shortest-route plans.

For each maze and scenario it prints the interference of the oracle joint plan (every robot
on its own smoothed shortest route, `mrdiff.evaluation.oracle`) under both timings: `rest`
(driven at the car's top speed x control period, then held at the goal: the first data set) and
`span` (resampled evenly to the horizon, arriving at t = H-1: the data contract of
docs/architecture.md, "Contract: trajectories").
No learned model is involved, so it runs in seconds; it is the ceiling a learned baseline
can be compared against. A maze given for a scenario replaces the scenario's own.

Run (from the repository root; maze and scenario paths are read from there):
    .venv/bin/python -m benchmarks.tools.interference_oracle [--mazes twin paper]
        [--scenarios paper ring] [--horizon 176]
Prints a table and, last, one JSON line.
"""

from __future__ import annotations

import json

from benchmarks.common import argument_parser
from mrdiff.evaluation.oracle import TIMINGS, oracle_metrics
from mrdiff.maze import load_maze
from mrdiff.scenarios.scenario import load_scenario


def oracle_table(mazes: list[str], scenarios: list[str], horizon: int) -> list[dict]:
    rows = []
    for scenario_name in scenarios:
        scenario = load_scenario(scenario_name)
        for maze_name in mazes or [scenario.maze]:
            maze = load_maze(maze_name)
            scenario.validate(maze)
            for timing in TIMINGS:
                metrics = oracle_metrics(
                    maze, scenario.starts(), scenario.goals(), horizon=horizon, timing=timing
                )
                rows.append(
                    {"maze": maze.name, "scenario": scenario.name, "timing": timing, **metrics}
                )
    return rows


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--mazes", nargs="*", default=[], help="maze names or YAML paths")
    parser.add_argument("--scenarios", nargs="+", default=["paper"], help="scenario names/paths")
    parser.add_argument("--horizon", type=int, default=176)
    args = parser.parse_args()
    rows = oracle_table(args.mazes, args.scenarios, args.horizon)
    print(f"{'maze':8s} {'scenario':9s} {'timing':6s} {'R_agent %':>9s} {'R_obs %':>8s} "
          f"{'min sep m':>9s} {'path m':>7s}")  # fmt: skip
    for r in rows:
        print(
            f"{r['maze']:8s} {r['scenario']:9s} {r['timing']:6s} {r['r_agent']:9.1f} "
            f"{r['r_obs']:8.1f} {r['min_separation_m']:9.2f} {r['path_length_m']:7.1f}"
        )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
