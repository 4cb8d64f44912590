"""Fewer DDPM sampling steps (`sampling_steps`) against the full 256, on the validation scenarios.

On the latest diffusion_checkpoint and mappo_critic of the mrdiff home (`make run`), plans
--repeats joint plans of each of --methods on each of --scenarios (validation scenarios
only: never the test scenarios paper, team8, team16) with the paper profile's settings and
one sample per plan (attempts 1), once per step count of --steps, the same initial noise
for every count. Prints per scenario, method and count: mean R_agent and R_obs (%), the
share of collision-free joint plans with its Wilson interval, the largest step ratio of any
plan (the plan-quality check's jump measure, bound 3) and the seconds per joint plan; each
method's R_agent drop against the baseline of the same repeat at the same count, and how
that drop differs from the first count's, paired by repeat (same initial noise), with its
bootstrap interval. The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.studies.sampling_steps [--steps 256 64 32 16]
"""

from __future__ import annotations

import dataclasses
import json
import time

from benchmarks.common import (
    VALIDATION,
    argument_parser,
    batch_config,
    latest_models,
    planning_profile,
    refuse_test_scenarios,
)
from mrdiff.evaluation.plans import evaluate_plans
from mrdiff.evaluation.stats import paired_comparison, wilson_interval
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--scenarios", nargs="+", default=list(VALIDATION))
    parser.add_argument(
        "--methods", nargs="+", default=["baseline", "guided", "collision_cost_profiled"]
    )
    parser.add_argument("--steps", type=int, nargs="+", default=[256, 64, 32, 16])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    refuse_test_scenarios(parser, args.scenarios, "compare samplers")
    model, critic = latest_models()
    base = batch_config(planning_profile(args.methods), args.methods, args.repeats, 0)
    base = dataclasses.replace(base, attempts=1)
    rows, drops = [], {}
    for name in args.scenarios:
        scenario = load_scenario(name)
        for steps in args.steps:
            config = dataclasses.replace(base, sampling_steps=steps)
            begin = time.perf_counter()
            metrics = evaluate_plans(plan_scenario(model, critic, scenario, config))
            took = time.perf_counter() - begin
            baseline = metrics.loc[metrics.method == "baseline"].set_index("repeat").r_agent
            for method, group in metrics.groupby("method", sort=False):
                free = int(group.collision_free.sum())
                row = {
                    "scenario": name,
                    "steps": steps,
                    "method": method,
                    "r_agent": float(group.r_agent.mean()),
                    "r_agent_std": float(group.r_agent.std()),
                    "r_obs": float(group.r_obs.mean()),
                    "collision_free": free / len(group),
                    "collision_free_interval": wilson_interval(free, len(group)),
                    "max_step_ratio": float(group.max_step_ratio.max()),
                    "plan_seconds": float(group.plan_seconds.mean()),
                }
                drop = ""
                if len(baseline) and method != "baseline":
                    per_repeat = group.set_index("repeat").r_agent - baseline
                    drops[name, method, steps] = per_repeat.sort_index().to_numpy()
                    row["drop"] = float(per_repeat.mean())
                    drop = f" drop {row['drop']:+6.1f}"
                    first = drops.get((name, method, args.steps[0]))
                    if steps != args.steps[0] and first is not None:
                        change = paired_comparison(first, drops[name, method, steps])
                        row["drop_change"] = change
                        drop += (
                            f" ({change['delta_mean']:+5.1f} [{change['ci_low']:+.1f},"
                            f" {change['ci_high']:+.1f}] against {args.steps[0]})"
                        )
                rows.append(row)
                low, high = row["collision_free_interval"]
                print(
                    f"{name:>9} {steps:>4} steps {method:>24}: R_agent {row['r_agent']:5.1f}"
                    f" +- {row['r_agent_std']:4.1f}{drop}  R_obs {row['r_obs']:4.1f}"
                    f"  free {100 * row['collision_free']:3.0f} % [{100 * low:.0f},"
                    f" {100 * high:.0f}]  step ratio {row['max_step_ratio']:4.1f}"
                    f"  {row['plan_seconds']:5.2f} s/plan",
                    flush=True,
                )
            print(f"{name:>9} {steps:>4} steps: {took:.1f} s in all", flush=True)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
