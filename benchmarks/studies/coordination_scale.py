"""Collision-free joint plans and plan time against the team size N, for every method.

On the latest diffusion_checkpoint and mappo_critic of the mrdiff home (`make run`; the
critic must be the set critic), with the profile's settings (configs/paper.yaml's
guided_plans). For each N of --sizes a team on a --spacing m grid crosses the paper maze from
(-10, -10) to (10, 10) along the shared route; with --scenarios, named scenarios instead (the
validation ones: ring convoy convoy8 convoy16 block16; settings are chosen there). Per team and
method: the share of collision-free joint plans over --repeats plans from independent noise
(one batch) with its 95 % Wilson interval, R_agent and R_obs, the share of robots that enter
a wall, the mean path, the largest step ratio, the seconds per plan of that batch, and, with
--alone, the seconds of one joint plan alone (the median of --runs after a warm-up).

Run: MRDIFF_HOME=.mrdiff .venv/bin/python -m benchmarks.studies.coordination_scale
     [--sizes 2 4 8 16 32 | --scenarios ring convoy convoy8 convoy16 block16] [--methods ...]
     [--repeats 10] [--alone] [--runs 1] [--spacing 1.2] [--seed 3] [--place-scale 0.003]
     [--attempts 3]
"""

from __future__ import annotations

import dataclasses
import json

from benchmarks.common import (
    add_attempts_option,
    argument_parser,
    batch_config,
    grid_team,
    latest_models,
    median_seconds,
    planning_profile,
    with_attempts,
)
from mrdiff.evaluation.plans import evaluate_plans, summarise
from mrdiff.planning.methods import METHODS
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario


def one_plan_seconds(model, critic, scenario, base, method: str, args) -> float:
    """The median seconds of one joint plan alone, after a warm-up plan."""
    alone = dataclasses.replace(
        base, methods=(method,), repeats=1, success_repeats=1, seed=args.seed
    )
    return median_seconds(lambda: plan_scenario(model, critic, scenario, alone), args.runs)


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    parser.add_argument("--scenarios", nargs="+", help="named scenarios instead of --sizes")
    parser.add_argument("--alone", action="store_true", help="also time one plan alone")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--spacing", type=float, default=1.2)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument(
        "--place-scale", type=float, help="the place term's weight (default: the profile's)"
    )
    add_attempts_option(parser)
    args = parser.parse_args()
    model, critic = latest_models()
    base = with_attempts(planning_profile(args.methods), args.attempts, args.methods)
    if args.place_scale is not None:
        guidance = dataclasses.replace(base.guidance, place_scale=args.place_scale)
        base = dataclasses.replace(base, guidance=guidance)
    teams = (
        [load_scenario(name) for name in args.scenarios]
        if args.scenarios
        else [grid_team(n, args.spacing) for n in args.sizes]
    )
    rows = []
    for scenario in teams:
        batch = batch_config(base, args.methods, args.repeats, args.seed)
        metrics = evaluate_plans(plan_scenario(model, critic, scenario, batch))
        summary = summarise(metrics).set_index("method")
        for method in args.methods:
            row = summary.loc[method]
            r = {
                "team": scenario.name,
                "n": scenario.n_robots,
                "method": method,
                "success": float(row.success),
                "first_success": float(row.first_success),
                "max_plan_s": float(row.plan_seconds_max),
                "low": float(row.success_low),
                "high": float(row.success_high),
                "r_agent": float(row.r_agent_mean),
                "r_obs": float(row.r_obs_mean),
                "in_wall_pct": float(row.in_wall_pct_mean),
                "path_m": float(row.path_length_m_mean),
                "max_step_ratio": float(row.max_step_ratio),
                "batch_s_per_plan": float(row.plan_seconds_mean),
            }
            if args.alone:
                r["one_plan_s"] = one_plan_seconds(model, critic, scenario, base, method, args)
            rows.append(r)
            alone = f", one plan alone {r['one_plan_s']:.2f} s" if args.alone else ""
            print(
                f"{scenario.name:>9} {method:>24}: collision-free {100 * r['success']:5.1f} % "
                f"[{100 * r['low']:.0f}, {100 * r['high']:.0f}] of {args.repeats} (first "
                f"sample {100 * r['first_success']:.0f} %), R_agent "
                f"{r['r_agent']:5.1f} %, R_obs {r['r_obs']:4.2f} %, in a wall "
                f"{r['in_wall_pct']:4.1f} %, path {r['path_m']:.1f} m, step ratio "
                f"{r['max_step_ratio']:.1f}, {r['batch_s_per_plan']:.2f} s a plan in the "
                f"batch (at most {r['max_plan_s']:.1f} s){alone}",
                flush=True,
            )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
