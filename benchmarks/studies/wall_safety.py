"""Wall safety of single-robot plans: every figure of the validity table, lever by lever.

Plans the fixed trips of configs/trips.yaml (--set validation, where every lever is tuned, or
--set test, planned once at the end) with the home's latest diffusion_checkpoint, sampled as
the pipeline samples them (DDPM on all the model's steps unless --steps), once per lever,
and prints for each: the share of wall-safe plans (body clear of every wall along every
step, swept), on trips of 30 m and more, plans with no centre in a wall, the deepest
penetration, path over the body's shortest route (median, worst), the largest step, plans
within the car's measured limits, and the seconds per plan with their ratio to the first
lever's, measured in the same run. Each rate comes with its 95 % Wilson interval. The last
line printed is one JSON object.

A lever is NAME or NAME:field=value,field=value with `WallSafetyConfig`'s fields, e.g.
  --lever plain --lever guide:clearance_scale=0.003,max_gradient=0.05 --lever k2:candidates=2

Run: MRDIFF_HOME=<home> DAGSTER_HOME=<home>/dagster \\
     .venv/bin/python -m benchmarks.studies.wall_safety [--set validation] [--n 100] [--lever ...]
"""

from __future__ import annotations

import dataclasses
import json

import yaml

from benchmarks.common import TRIPS, argument_parser, cpu_name, stored, with_smoothing
from mrdiff.evaluation.execution import ExecutionConfig, drive_single_plans
from mrdiff.evaluation.validity import PairSetConfig, pair_set, share, validity_summary
from mrdiff.guidance.wall_safety import WallSafetyConfig, sample_wall_safe
from mrdiff.maze import load_maze
from mrdiff.sim.follow import FollowerConfig
from mrdiff.sim.limits import car_dynamics


def parse_lever(text: str) -> tuple[str, WallSafetyConfig]:
    name, _, fields = text.partition(":")
    types = {f.name: f.type for f in dataclasses.fields(WallSafetyConfig)}
    values = {}
    for item in filter(None, fields.split(",")):
        key, _, raw = item.partition("=")
        if key not in types:
            raise SystemExit(f"unknown lever field {key!r}; accepted: {sorted(types)}")
        values[key] = None if raw == "None" else yaml.safe_load(raw)
    return name, WallSafetyConfig(**values)


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--set", choices=["validation", "test"], default="validation")
    parser.add_argument("--n", type=int, help="the set's first N trips only")
    parser.add_argument("--steps", type=int, help="DDPM steps (default: all the model's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampler's noise")
    parser.add_argument(
        "--drive", action="store_true", help="also drive every plan by a car in MuJoCo"
    )
    parser.add_argument(
        "--heading-distance",
        type=float,
        nargs="+",
        default=[0.0],
        help="with --drive: the car starts facing the first plan state this far away (m); "
        "each value drives every plan once",
    )
    parser.add_argument(
        "--smoothing", type=float, help="the model's smoothing prior tau (default: its own)"
    )
    parser.add_argument("--lever", action="append", default=None, help="NAME[:field=value,...]")
    args = parser.parse_args()
    levers = [parse_lever(text) for text in (args.lever or ["plain"])]
    config = PairSetConfig(**yaml.safe_load(TRIPS.read_text())[args.set])
    maze = load_maze("paper")
    starts, goals = pair_set(maze, config)
    if args.n:
        starts, goals = starts[: args.n], goals[: args.n]
    # Smoothing acts at sampling only: the same weights, another prior.
    model = with_smoothing(stored("diffusion_checkpoint"), args.smoothing)
    dynamics = car_dynamics()
    print(f"{cpu_name()}; {args.set} trips: {len(starts)} (seed {config.seed})", flush=True)
    rows, first = [], None
    for name, lever in levers:
        plans, validity = sample_wall_safe(
            model,
            starts,
            goals,
            maze,
            lever,
            seed=args.seed,
            steps=args.steps,
            dynamics=dynamics,
        )
        summary = validity_summary(validity)
        if args.drive:
            for distance in args.heading_distance:
                follower = FollowerConfig(start_heading_distance=distance)
                runs = drive_single_plans(
                    plans[..., :2], goals, "paper", ExecutionConfig(follower=follower)
                )
                summary |= share(runs["clean"], f"car_clean_{distance:g}")
        per_plan = validity["seconds"] / len(starts)
        first = first or per_plan
        row = {
            "lever": name,
            **dataclasses.asdict(lever),
            **summary,
            "seconds_per_plan": per_plan,
            "time_ratio": per_plan / first,
            "mean_attempts": float(validity["attempt"].mean()),
        }
        rows.append(row)
        print(format_row(row), flush=True)
    print(json.dumps(rows))


def rate(row: dict, prefix: str) -> str:
    if not row.get(f"{prefix}_n"):
        return "n/a"
    return (
        f"{100 * row[f'{prefix}_share']:.1f} % [{100 * row[f'{prefix}_low']:.1f}, "
        f"{100 * row[f'{prefix}_high']:.1f}] of {row[f'{prefix}_n']:.0f}"
    )


def format_row(row: dict) -> str:
    return (
        f"{row['lever']}: wall-safe {rate(row, 'wall_safe')}; >= 30 m "
        f"{rate(row, 'wall_safe_long')}; no centre in a wall {rate(row, 'centre_free')}; "
        f"deepest {row['deepest_penetration_m']:.3f} m; path/route median "
        f"{row['route_ratio_median']:.3f}, worst {row['route_ratio_max']:.3f}; largest step "
        f"{row['max_step_m']:.3f} m; within the car's limits {rate(row, 'within_limits')}; "
        f"valid {rate(row, 'valid')}; {row['seconds_per_plan']:.3f} s a plan "
        f"({row['time_ratio']:.2f}x), {row['mean_attempts']:.2f} samples a plan"
        + "".join(
            f"; cars clean (heading at {key[10:-2]} m) {rate(row, key[:-2])}"
            for key in row
            if key.startswith("car_clean_") and key.endswith("_n")
        )
    )


if __name__ == "__main__":
    main()
