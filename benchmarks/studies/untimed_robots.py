"""Why the model planner leaves robots without a timing: each problem's time alone, and the
pairs no order of timing separates.

Two measurements per set of a split of configs/problems.yaml (validation by default):
- **Alone** (no model): each robot's route along the maze's geodesic at the body's clearance
  (0.25 m cells, lightly smoothed: near the shortest), driven as fast as the car allows, from
  rest to rest within its acceleration, top speed and lateral limits. A problem whose slowest
  robot needs more states than the horizon is out of reach of a planner on such routes; the
  spare states are the time the robots have to wait for each other.
- **The first timing** (the home's diffusion model): the paths `plan_with_model` samples first
  (the same noise as `benchmarks.studies.per_robot_problems`), timed as it times them, on
  their own paths only (no lane choices). For each robot left without a timing, the robots
  whose timed plan alone leaves it none (`blockers`); each such pair is timed again by
  itself, in both orders. A pair that neither order separates cannot be freed by timing
  these paths: one of them must change. Such pairs
  are classed by how the paths meet where they come closest (the same way: one robot would
  have to overtake the other on one line; head-on; across), counted where one robot's start
  and goal both lie within the timing's blocking distance of the other's path (the other
  must pass it before it leaves and after it has stopped), and timed again with both paths
  stretched to twice the horizon (a pair that more time frees lacked the time to wait).

    python -m benchmarks.studies.untimed_robots --alone-only          # 1 min, no store
    MRDIFF_HOME=.mrdiff python -m benchmarks.studies.untimed_robots --count 4 \\
        --sets swap8 crossing16

Prints one JSON row per set; the last line is the rows' totals as one JSON object.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter

import numpy as np
import yaml

from benchmarks.common import HORIZON, ROOT, argument_parser, cpu_name, stored_diffusion_model
from mrdiff.coordination.dependency_timing import drive_in_order, speed_caps
from mrdiff.coordination.per_robot import ModelPlannerConfig, blockers, sample_paths, stretched
from mrdiff.coordination.retiming import RetimingConfig, arc_lengths, retime_robots
from mrdiff.evaluation.oracle import shortest_route
from mrdiff.maze import load_maze
from mrdiff.scenarios.problem_sets import problem_set, split_sets
from mrdiff.sim.car import ROBOT_RADIUS

PROBLEMS = ROOT / "configs" / "problems.yaml"


def fastest_states(path: np.ndarray, retiming: RetimingConfig) -> int:
    """States (the start's included) the car needs along the polyline path [K, 2] from rest
    to rest, at full acceleration, top speed and lateral limits (limit_share 1)."""
    full = dataclasses.replace(retiming, limit_share=1.0)
    arc = arc_lengths(path)
    limit = 20 * HORIZON
    s = drive_in_order(
        [np.array([0.0, arc[-1]])],
        [speed_caps(path, arc, full)],
        [[]],
        horizon=limit,
        accel=full.planned_accel,
        dt=full.control_period,
    )[0]
    there = np.flatnonzero(s >= arc[-1] - 1e-9)
    return int(there[0]) + 1 if len(there) else limit


def states_alone(problem, maze, retiming: RetimingConfig) -> list[int]:
    """`fastest_states` of each robot of the problem along its shortest body-safe route."""
    return [
        fastest_states(
            shortest_route(maze, np.array(s), np.array(g), clearance=ROBOT_RADIUS, smooth=5),
            retiming,
        )
        for s, g in problem.robots
    ]


def meeting_way(a: np.ndarray, b: np.ndarray) -> str:
    """How paths a and b [H, 2] meet where they come closest: "same way", "head-on" or
    "across" (their directions' cosine over 1 m either side above 0.5, below -0.5, between)."""
    gaps = np.linalg.norm(a[:, None] - b[None], axis=-1)
    i, j = np.unravel_index(np.argmin(gaps), gaps.shape)

    def direction(path, k):
        arc = arc_lengths(path)
        low = np.searchsorted(arc, arc[k] - 1.0)
        high = min(len(path) - 1, np.searchsorted(arc, arc[k] + 1.0))
        step = path[high] - path[low]
        return step / max(np.linalg.norm(step), 1e-9)

    cos = float(direction(a, i) @ direction(b, j))
    return "same way" if cos > 0.5 else "head-on" if cos < -0.5 else "across"


def places_on_path(a: np.ndarray, b: np.ndarray, reach: float) -> bool:
    """Whether one of paths a and b [H, 2] has both its start and its goal within reach of
    the other path: the other must pass it while it waits at its start and after it has
    stopped at its goal, which no timing does on one line."""

    def near(point, path):
        return np.linalg.norm(path - point, axis=-1).min() < reach

    return bool((near(a[0], b) and near(a[-1], b)) or (near(b[0], a) and near(b[-1], a)))


def either_order(pair: np.ndarray, config: ModelPlannerConfig) -> bool:
    """Whether the two paths [2, H, 2] have a timing in one order or the other."""
    for first, second in ((0, 1), (1, 0)):
        own = retime_robots(pair[first][None], config.retiming)[0]
        if not retime_robots(pair[second][None], config.retiming, fixed=own)[1]:
            return True
    return False


def first_timing(model, problem, maze, config: ModelPlannerConfig, seed: int) -> dict:
    """The first timing's robots without one, their blockers and the pairs no order frees."""
    starts, goals = problem.starts(), problem.goals()
    paths = sample_paths(model, starts, goals, maze, config, seed=seed)
    timed, unresolved = retime_robots(paths, config.retiming)
    kept = [r for r in range(len(timed)) if r not in unresolved]
    reach = config.retiming.separation + config.retiming.margin
    alone, one_blocker, no_order, parked_on_path, with_time = 0, 0, Counter(), 0, 0
    for robot in unresolved:
        if retime_robots(paths[robot][None], config.retiming)[1]:
            alone += 1  # no timing even with nobody else: its path is too long
            continue
        found = blockers(paths[robot], timed, kept, config.retiming)
        one_blocker += bool(found)
        for other in found:
            pair = paths[[robot, other]]
            if not either_order(pair, config):
                no_order[meeting_way(*pair)] += 1
                parked_on_path += places_on_path(*pair, reach)
                with_time += either_order(stretched(pair, 2 * len(pair[0])), config)
    return {
        "robots": len(starts),
        "untimed": len(unresolved),
        "untimed_alone": alone,
        "untimed_by_one": one_blocker,
        "no_order_pairs": dict(no_order),
        "no_order_parked_on_path": parked_on_path,
        "no_order_freed_by_twice_the_time": with_time,
    }


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--split", default="validation", choices=["validation"])
    parser.add_argument(
        "--sets", nargs="*", help="set names (random8, swap16, ...); all by default"
    )
    parser.add_argument("--count", type=int, help="the first COUNT problems of each set")
    parser.add_argument("--alone-only", action="store_true", help="no model: the time alone only")
    parser.add_argument(
        "--separation-scale",
        type=float,
        default=0.0,
        help="weight of the team separation term (0, as in docs/results.md: each path alone)",
    )
    args = parser.parse_args()
    config = ModelPlannerConfig(separation_scale=args.separation_scale)
    model = None if args.alone_only else stored_diffusion_model()
    horizon = model.horizon if model is not None else HORIZON
    maze = load_maze("paper")
    split = yaml.safe_load(PROBLEMS.read_text())[args.split]
    print(f"{cpu_name()}; split {args.split} (seed {split['seed']}); horizon {horizon}", flush=True)
    totals: Counter = Counter()
    for set_config in split_sets(split):
        if args.sets and set_config.name not in args.sets:
            continue
        problems = problem_set(set_config, maze)[: args.count]
        slowest = [max(states_alone(p, maze, config.retiming)) for p in problems]
        row = {
            "set": set_config.name,
            "problems": len(problems),
            "within_horizon_alone": sum(s <= horizon for s in slowest),
            "slowest_robot_states": [min(slowest), int(np.median(slowest)), max(slowest)],
        }
        if model is not None:
            counts: Counter = Counter()
            pairs: Counter = Counter()
            for index, problem in enumerate(problems):
                found = first_timing(model, problem, maze, config, seed=index)
                pairs.update(found.pop("no_order_pairs"))
                counts.update(found)
            row.update(counts, no_order_pairs=dict(pairs))
            totals.update(counts)
            totals.update({f"no_order {k}": v for k, v in pairs.items()})
        totals.update(problems=len(problems), within_horizon_alone=row["within_horizon_alone"])
        print(json.dumps(row), flush=True)
    print(json.dumps(dict(totals)))


if __name__ == "__main__":
    main()
