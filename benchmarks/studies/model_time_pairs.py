"""Why the model planner's pairs resist from 16 robots: three cheap measurements.

On the first problems of validation sets of configs/problems.yaml, with the home's diffusion
model and the model planner's paths (the team's, on the same noise as
`benchmarks.studies.per_robot_problems`: noise k for problem k):
- **pairs at the model's own time**, before any timing: the pairs closer than the criterion's
  0.508 m along every step, the bodies at a wall and the robots over the car's limits, at
  each separation weight given;
- **conflict repair at the model's time** (as MMD plans, no timing): round after round, a
  vertex cover of the pairs closer than `--repair-distance` is sampled again with the
  conflict term against every other robot's plan; printed, the pairs left after each round,
  and at the end the robots over the car's limits and at a wall;
- **the first timing with and without lane choices**: the robots it leaves without a
  timing.

    MRDIFF_HOME=.mrdiff python -m benchmarks.studies.model_time_pairs --sets swap16 \\
        crossing16 --count 3 --separation 0.003 0.01 0.03

Prints one JSON row per problem.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from benchmarks.common import argument_parser, first_problems, stored_diffusion_model
from mrdiff.coordination.lanes import lane_alternatives
from mrdiff.coordination.per_robot import ModelPlannerConfig, sample_paths
from mrdiff.coordination.retiming import retime_robots
from mrdiff.evaluation.metrics import pair_step_distances
from mrdiff.evaluation.success import SuccessCriterion, robot_checks
from mrdiff.maze import load_maze


def close_pairs(paths: np.ndarray, distance: float) -> np.ndarray:
    """[P, 2]: the pairs (i < j) of paths [N, H, 2] closer than distance along some step."""
    pairs, gaps = pair_step_distances(paths)
    return pairs[gaps.min(axis=1) < distance]


def vertex_cover(pairs: np.ndarray, robots: int) -> list[int]:
    """Robots touching every pair [P, 2]: greedily the robot in the most pairs left (the
    lowest index among equals), until none is left."""
    left, chosen = [tuple(pair) for pair in np.asarray(pairs, int)], []
    while left:
        robot = int(np.argmax(np.bincount(np.ravel(left), minlength=robots)))
        chosen.append(robot)
        left = [pair for pair in left if robot not in pair]
    return sorted(chosen)


def repair(model, starts, goals, maze, config, paths, seed, rounds, distance):
    """The conflict repair's pairs left after each round, and the final paths."""
    left = [len(close_pairs(paths, distance))]
    for number in range(rounds):
        chosen = vertex_cover(close_pairs(paths, distance), len(paths))
        if not chosen:
            break
        others = [r for r in range(len(paths)) if r not in chosen]
        draw = int(np.random.SeedSequence([seed, number + 1]).generate_state(1)[0])
        paths = paths.copy()
        paths[chosen] = sample_paths(
            model, starts, goals, maze, config, seed=draw, robots=chosen, fixed=paths[others]
        )
        left.append(len(close_pairs(paths, distance)))
    return left, paths


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--sets", nargs="+", default=["swap16", "crossing16"])
    parser.add_argument("--count", type=int, default=3, help="the first COUNT problems a set")
    parser.add_argument("--separation", type=float, nargs="+", default=[0.003])
    parser.add_argument("--repair-rounds", type=int, default=10)
    parser.add_argument("--repair-distance", type=float, default=0.6)
    parser.add_argument("--repair-scale", type=float, default=0.003, help="conflict weight")
    args = parser.parse_args()
    model = stored_diffusion_model()
    maze = load_maze("paper")
    criterion = SuccessCriterion()
    base = ModelPlannerConfig()
    for set_name, index, problem in first_problems(args.sets, args.count, maze):
        starts, goals = problem.starts(), problem.goals()
        row: dict = {"set": set_name, "problem": index}
        for scale in args.separation:
            config = dataclasses.replace(base, separation_scale=scale)
            paths = sample_paths(model, starts, goals, maze, config, seed=index)
            checks = robot_checks(paths, maze, criterion)
            row[f"pairs_at_{scale}"] = len(close_pairs(paths, criterion.separation))
            row[f"walls_at_{scale}"] = int((~checks["wall_safe"]).sum())
            row[f"over_limits_at_{scale}"] = int((~checks["within_limits"]).sum())
        paths = sample_paths(model, starts, goals, maze, base, seed=index)
        without = retime_robots(paths, base.retiming)[1]
        lanes = lane_alternatives(paths, maze, base.lane_choices, clearance=base.lane_clearance)
        row["untimed"] = len(without)
        row["untimed_with_lanes"] = len(retime_robots(paths, base.retiming, alternatives=lanes)[1])
        config = dataclasses.replace(base, conflict_scale=args.repair_scale)
        left, repaired = repair(
            model, starts, goals, maze, config, paths, index, args.repair_rounds,
            args.repair_distance,
        )  # fmt: skip
        checks = robot_checks(repaired, maze, criterion)
        row["repair_pairs_by_round"] = left
        row["repair_over_limits"] = int((~checks["within_limits"]).sum())
        row["repair_walls"] = int((~checks["wall_safe"]).sum())
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
