"""How much the diffusion model's draws for one trip differ from one noise to another.

The model planner's rounds give a robot at fault a fresh path from fresh noise, and its
sampler draws a path that is not wall-safe again; both assume that another draw is another
path. On the first problems of validation sets of configs/problems.yaml, every robot's path
is drawn `--draws` times (noise seeds 0, 1, ...) by the plain sampler (no guidance, one
attempt) and by the model planner's own (`sample_paths`: wall cost, place and separation
terms, attempts). Printed per problem and sampler: the spread of each robot's draws (the
largest distance between two of its draws at one state), its median and largest over the
robots, and the robots whose every draw, or some draw, is not wall-safe.

    MRDIFF_HOME=.mrdiff python -m benchmarks.studies.draw_spread --sets random32 --count 3

Prints one JSON row per problem and sampler.
"""

from __future__ import annotations

import dataclasses
import json
from itertools import combinations

import numpy as np

from benchmarks.common import argument_parser, first_problems, stored_diffusion_model
from mrdiff.coordination.per_robot import ModelPlannerConfig, sample_paths
from mrdiff.evaluation.success import SuccessCriterion, robot_checks
from mrdiff.maze import load_maze


def draw_spread(draws: np.ndarray) -> np.ndarray:
    """[R]: for draws [K, R, H, 2] of R robots' paths, the largest distance between two draws
    of a robot at one state (0 for a single draw)."""
    spread = np.zeros(draws.shape[1])
    for a, b in combinations(range(len(draws)), 2):
        spread = np.maximum(spread, np.linalg.norm(draws[a] - draws[b], axis=-1).max(axis=-1))
    return spread


def samplers() -> dict[str, ModelPlannerConfig]:
    """The plain sampler and the model planner's, as planner configs for `sample_paths`."""
    planner = ModelPlannerConfig()
    plain_walls = dataclasses.replace(planner.wall_safety, clearance_scale=0.0, attempts=1)
    plain = dataclasses.replace(
        planner, wall_safety=plain_walls, place_scale=0.0, separation_scale=0.0
    )
    return {"plain": plain, "planner": planner}


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--sets", nargs="+", default=["random32"])
    parser.add_argument("--count", type=int, default=3, help="the first COUNT problems a set")
    parser.add_argument("--draws", type=int, default=4, help="draws of every path")
    args = parser.parse_args()
    model = stored_diffusion_model()
    maze = load_maze("paper")
    criterion = SuccessCriterion()
    for set_name, index, problem in first_problems(args.sets, args.count, maze):
        starts, goals = problem.starts(), problem.goals()
        for name, config in samplers().items():
            draws = np.array([
                sample_paths(model, starts, goals, maze, config, seed=seed)
                for seed in range(args.draws)
            ])  # fmt: skip
            safe = np.array([robot_checks(d, maze, criterion)["wall_safe"] for d in draws])
            spread = draw_spread(draws)
            row = {
                "set": set_name,
                "problem": index,
                "sampler": name,
                "spread_median_m": round(float(np.median(spread)), 3),
                "spread_max_m": round(float(spread.max()), 3),
                "unsafe_every_draw": int((~safe).all(axis=0).sum()),
                "unsafe_some_draw": int((~safe).any(axis=0).sum()),
            }
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
