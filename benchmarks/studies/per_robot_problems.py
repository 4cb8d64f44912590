"""Per-robot problem sets: our model planner beside the classical grid planner, by the strict
criterion, set by set.

Each set of a split of configs/problems.yaml (--split validation, where choices are made; the
test split is planned once, at the end) is planned by both planners in one run, problem by
problem: the model planner (`mrdiff.coordination.per_robot.plan_with_model`, the home's latest
diffusion_checkpoint) and the grid planner (`mrdiff.coordination.grid_planner.plan_on_grid`,
pymapf). Printed per set and planner: successes with the 95 % Wilson interval, the failures by
reason (pair, wall, dynamics, goal, time), the median seconds to a successful plan, and the
ratio of the planners' median seconds over the problems both planned.

    MRDIFF_HOME=.mrdiff python -m benchmarks.studies.per_robot_problems --split validation \
        --count 4 --sets random8 swap8
    python -m benchmarks.studies.per_robot_problems --split validation --planners grid

`--grid-horizon N` gives the grid planner plans of N states instead of the model's horizon:
how much time a set's problems need, beside the horizon both planners are held to.
`--planners routes` plans every robot on its shortest body route, timed and laned as the
model planner's paths, with no model (`plan_on_routes`): the simplest alternative to it.
`--cars` also drives every plan on the cars (`mrdiff.evaluation.execution.joint_runs`) and
prints the clean runs (no contact, every car at rest at its goal 3 s on) beside the successes;
`--cars 0.3 0` drives the same plans once for each distance the cars start facing along their
plan (`FollowerConfig.start_heading_distance`), a paired comparison of the start heading.
`--separation` sets the distance the model planner's and the routes' timing keeps between
robots.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import Counter

import numpy as np
import pandas as pd
import yaml

from benchmarks.common import HORIZON, ROOT, argument_parser, cpu_name, stored_diffusion_model
from mrdiff.coordination.compare import car_plan_table, plan_rows
from mrdiff.coordination.grid_planner import GridPlannerConfig, plan_on_grid
from mrdiff.coordination.per_robot import ModelPlannerConfig, plan_on_routes, plan_with_model
from mrdiff.evaluation.execution import ExecutionConfig, joint_runs
from mrdiff.evaluation.stats import wilson_interval
from mrdiff.evaluation.success import SuccessCriterion
from mrdiff.maze import load_maze
from mrdiff.scenarios.problem_sets import problem_set, split_sets
from mrdiff.sim.follow import FollowerConfig

PROBLEMS = ROOT / "configs" / "problems.yaml"
# The model planner's fields (m or weights) that a flag of the same name sets.
MODEL_FLAGS = {
    "separation_scale": "the model planner's separation weight between the robots of a draw, "
    "sampled as one team (0: each path alone)",
    "separation_margin": "the distance (m) the separation term pushes below",
    "path_smoothing": "the window (m) of the moving average over each sampled path (0: off)",
    "wall_margin": "the model planner's room beyond the body radius (m) a path keeps from the "
    "walls before it drives its route instead (0: only a path that is not wall-safe)",
    "lane_offset": "the model planner's keep-right shift of each path (m; 0: off)",
}


def clean_runs(problems: list, results: dict, start_heading: float) -> dict:
    """Per planner: whether each problem's plan, driven by the cars facing their plan's
    point `start_heading` m on, ran clean (a problem without a plan did not)."""
    rows = [
        plan_rows(problem.name, planner, result, problem.goals())
        for planner, planned in results.items()
        for problem, result in zip(problems, planned, strict=True)
    ]
    follower = FollowerConfig(start_heading_distance=start_heading)
    execution = dataclasses.replace(ExecutionConfig(), follower=follower)
    table = car_plan_table(pd.concat(rows, ignore_index=True), "paper")
    runs = joint_runs(table, execution) if len(table) else table.assign(clean=False)
    clean = {(r.scenario, r.method): bool(r.clean) for r in runs.itertuples()}
    return {
        planner: [clean.get((problem.name, planner), False) for problem in problems]
        for planner in results
    }


def summary(name: str, planner: str, results: list, clean: dict | None = None) -> dict:
    """One printed row: successes, interval, failures by reason, median seconds to success,
    and given clean ({start heading: per problem}), the clean car runs."""
    wins = [r for r in results if r.verdict["success"]]
    low, high = wilson_interval(len(wins), len(results))
    clean = clean or {}
    cars = {f"clean_runs_{h}": f"{sum(c)}/{len(c)}" for h, c in clean.items()}
    cars |= {f"clean_{h}": c for h, c in clean.items()}
    return {
        "set": name,
        "planner": planner,
        "success": f"{len(wins)}/{len(results)}",
        "interval": [round(low, 3), round(high, 3)],
        "failures": dict(Counter(r.verdict["failure"] for r in results if r.verdict["failure"])),
        "median_seconds_to_success": round(float(np.median([r.seconds for r in wins])), 2)
        if wins
        else None,
        "median_seconds": round(float(np.median([r.seconds for r in results])), 2),
        "successes": [bool(r.verdict["success"]) for r in results],
        "routed_robots": [len(r.routed) for r in results],
        **cars,
    }


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--split", default="validation", choices=["validation", "test"])
    parser.add_argument(
        "--sets", nargs="*", help="set names (random8, swap16, ...); all by default"
    )
    parser.add_argument("--count", type=int, help="the first COUNT problems of each set")
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument(
        "--sampling-steps",
        type=int,
        default=ModelPlannerConfig.sampling_steps,
        help="the model planner's DDPM steps (0: all of the model's)",
    )
    for name, text in MODEL_FLAGS.items():
        flag = "--" + name.replace("_", "-")
        parser.add_argument(flag, type=float, default=getattr(ModelPlannerConfig, name), help=text)
    parser.add_argument(
        "--lane-choices",
        type=float,
        nargs="*",
        default=list(ModelPlannerConfig.lane_choices),
        help="lanes beside a path (m to its right; negative: left) the model planner's timing "
        "tries when the path finds none (the planner's by default; the flag alone: none)",
    )
    parser.add_argument(
        "--no-route-fallback",
        action="store_true",
        help="the model planner keeps a path that is not wall-safe after the sampler's attempts "
        "instead of driving the maze's shortest route",
    )
    parser.add_argument(
        "--timing-horizon",
        type=int,
        help="states of the model planner's joint plans (default: the model's horizon)",
    )
    parser.add_argument(
        "--grid-horizon",
        type=int,
        help="states of the grid planner's plans (default: the model's horizon, as the "
        "model planner's)",
    )
    parser.add_argument(
        "--planners",
        nargs="+",
        default=["model", "grid"],
        choices=["model", "grid", "routes"],
        help="routes: every robot on its shortest route, timed and laned as the model "
        "planner's paths, no model (the simplest alternative to it)",
    )
    parser.add_argument(
        "--separation",
        type=float,
        default=ModelPlannerConfig().retiming.separation,
        help="the distance (m) the model planner's and the routes' timing keeps between robots",
    )
    parser.add_argument(
        "--cars",
        type=float,
        nargs="*",
        metavar="START_HEADING",
        help="drive every plan on the cars and print the clean runs, once for each distance "
        "(m) the cars start facing along their plan (the flag alone: the follower's default)",
    )
    parser.add_argument("--out", help="write the rows as JSON lines to this file")
    args = parser.parse_args()
    model = stored_diffusion_model() if "model" in args.planners else None
    horizon = model.horizon if model else HORIZON  # the paper profile's without a model
    grid_horizon = args.grid_horizon or horizon
    routes_horizon = args.timing_horizon or horizon  # the model planner's
    maze = load_maze("paper")
    split = yaml.safe_load(PROBLEMS.read_text())[args.split]
    criterion = SuccessCriterion(time_limit=args.time_limit)
    model_config = ModelPlannerConfig(
        criterion=criterion,
        sampling_steps=args.sampling_steps or None,
        **{name: getattr(args, name) for name in MODEL_FLAGS},
        lane_choices=tuple(args.lane_choices),
        timing_horizon=args.timing_horizon,
        route_fallback=not args.no_route_fallback,
        retiming=dataclasses.replace(ModelPlannerConfig().retiming, separation=args.separation),
    )
    grid_config = GridPlannerConfig(criterion=criterion)
    headings = args.cars or [FollowerConfig().start_heading_distance]
    print(
        f"{cpu_name()}; split {args.split} (seed {split['seed']}); plans of "
        f"{args.timing_horizon or horizon} states (model planner), {grid_horizon} (grid)",
        flush=True,
    )
    rows = []
    for config in split_sets(split):
        if args.sets and config.name not in args.sets:
            continue
        problems = problem_set(config, maze)[: args.count]
        results = {planner: [] for planner in args.planners}
        begin = time.perf_counter()
        for index, problem in enumerate(problems):
            starts, goals = problem.starts(), problem.goals()
            if model is not None:
                plan = plan_with_model(model, starts, goals, maze, model_config, seed=index)
                results["model"].append(plan)
            if "grid" in results:
                plan = plan_on_grid(starts, goals, maze, grid_horizon, grid_config)
                results["grid"].append(plan)
            if "routes" in results:
                plan = plan_on_routes(starts, goals, maze, routes_horizon, model_config)
                results["routes"].append(plan)
        ratio = None
        if "model" in results and "grid" in results:
            median = {k: np.median([r.seconds for r in v]) for k, v in results.items()}
            ratio = median["model"] / median["grid"]
        clean = {
            heading: clean_runs(problems, results, heading)
            for heading in (headings if args.cars is not None else [])
        }
        for planner, planned in results.items():
            mine = {heading: runs[planner] for heading, runs in clean.items()}
            row = summary(config.name, planner, planned, mine)
            row["model_over_grid_time"] = ratio
            rows.append(row)
            print(json.dumps(row), flush=True)
        print(f"  ({time.perf_counter() - begin:.0f} s for the set)", flush=True)
    if args.out:
        with open(args.out, "w") as out:
            out.writelines(json.dumps(row) + "\n" for row in rows)


if __name__ == "__main__":
    main()
