"""Collision-free plans and what the cars make of them, per method, on named scenarios.

On the latest diffusion_checkpoint and mappo_critic of the mrdiff home (`make run`), with the
profile's settings (configs/paper.yaml's guided_plans): --repeats joint plans per scenario
and method (one batch, seed --seed), their collision-free share, and the same plans driven by
the cars (`mrdiff.evaluation.execution.execute_plans`, all cars of a joint plan in one MuJoCo
world):
car-car and car-wall contact in percent of robot-timesteps, the share of cars at their goal
and the mean tracking error. Meant for choosing a method on the validation scenarios by what
the cars do as well as by the plans.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python -m benchmarks.studies.coordination_driven
     [--scenarios block16 convoy16] [--methods collision_cost_profiled guided_profiled]
     [--repeats 10] [--seed 1] [--attempts 3] [--torch-threads 2] [--retiming-separation 0.7]
     [--sampling-steps 32]
"""

from __future__ import annotations

import dataclasses

from benchmarks.common import (
    add_attempts_option,
    argument_parser,
    batch_config,
    latest_models,
    planning_profile,
    with_attempts,
)
from mrdiff.evaluation.execution import execute_plans, execution_metrics
from mrdiff.evaluation.plans import evaluate_plans, summarise
from mrdiff.planning.methods import METHODS
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--scenarios", nargs="+", default=["block16", "convoy16"])
    parser.add_argument(
        "--methods",
        nargs="+",
        default=["collision_cost_profiled", "guided_profiled"],
        choices=METHODS,
    )
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--torch-threads", type=int, help="torch threads of the planner (default: the profile's)"
    )
    add_attempts_option(parser)
    parser.add_argument(
        "--retiming-separation", type=float, help="m kept in re-timing (default: the profile's)"
    )
    parser.add_argument(
        "--sampling-steps", type=int, help="DDPM steps a plan takes (default: the profile's, all)"
    )
    args = parser.parse_args()
    model, critic = latest_models()
    config = batch_config(planning_profile(args.methods), args.methods, args.repeats, args.seed)
    if args.torch_threads is not None:
        config = dataclasses.replace(config, torch_threads=args.torch_threads)
    config = with_attempts(config, args.attempts, args.methods)
    if args.retiming_separation is not None:
        retiming = dataclasses.replace(config.retiming, separation=args.retiming_separation)
        config = dataclasses.replace(config, retiming=retiming)
    if args.sampling_steps is not None:
        config = dataclasses.replace(config, sampling_steps=args.sampling_steps)
    for name in args.scenarios:
        plans = plan_scenario(model, critic, load_scenario(name), config)
        planned = summarise(evaluate_plans(plans)).set_index("method")
        driven = execution_metrics(execute_plans(plans)).groupby("method").mean(numeric_only=True)
        for method in args.methods:
            p, d = planned.loc[method], driven.loc[method]
            print(
                f"{name:>9} {method:>24}: collision-free {100 * p.success:5.1f} % "
                f"[{100 * p.success_low:.0f}, {100 * p.success_high:.0f}] of {args.repeats} "
                f"(first sample {100 * p.first_success:.0f} %, at most "
                f"{p.plan_seconds_max:.1f} s); "
                f"cars: car-car contact {d.car_contact_pct:.2f} %, car-wall "
                f"{d.wall_contact_pct:.2f} %, at goal {d.goal_reach_pct:.0f} %, tracking "
                f"{d.tracking_error_mean_m:.3f} m",
                flush=True,
            )


if __name__ == "__main__":
    main()
