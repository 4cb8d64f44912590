"""The guide with the set critic's written gradient against plain autograd, on real plans.

On the latest diffusion_checkpoint and mappo_critic of the mrdiff home (`make run`), plans
--repeats joint plans of each of --methods on each of --scenarios twice in this process,
with the profile's settings (attempts 1): once with the critic's written gradient of its
neighbourhood features (what guided_plans runs), once with the same features left to plain
autograd (`benchmarks.common.reference_neighbourhood`, the critic's earlier code), in
alternating order per scenario. Prints each method's mean R_agent both ways, the
largest difference of any plan state, and the seconds of each batch. The last line printed
is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.guide_gradient [--scenarios paper team8 team16]
"""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np

from benchmarks.common import (
    argument_parser,
    batch_config,
    latest_models,
    planning_profile,
    reference_neighbourhood,
)
from mrdiff.critics.team import SetValueNet
from mrdiff.evaluation.plans import evaluate_plans
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario

WRITTEN = SetValueNet._neighbourhood


def planned(model, critic, scenario, config, features) -> tuple[float, object]:
    SetValueNet._neighbourhood = features
    try:
        begin = time.perf_counter()
        plans = plan_scenario(model, critic, scenario, config)
        return time.perf_counter() - begin, plans
    finally:
        SetValueNet._neighbourhood = WRITTEN


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--scenarios", nargs="+", default=["paper", "team8", "team16"])
    parser.add_argument("--methods", nargs="+", default=["baseline", "guided"])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    model, critic = latest_models()
    config = batch_config(planning_profile(args.methods), args.methods, args.repeats, 0)
    config = dataclasses.replace(config, attempts=1)
    variants = {"written": WRITTEN, "autograd": reference_neighbourhood}
    rows = []
    for index, name in enumerate(args.scenarios):
        scenario = load_scenario(name)
        order = list(variants) if index % 2 == 0 else list(variants)[::-1]
        results = {v: planned(model, critic, scenario, config, variants[v]) for v in order}
        states = {v: plans[["x", "y"]].to_numpy() for v, (_, plans) in results.items()}
        row = {
            "scenario": name,
            "largest_state_difference_m": float(
                np.abs(states["written"] - states["autograd"]).max()
            ),
        }
        for variant, (seconds, plans) in results.items():
            metrics = evaluate_plans(plans)
            row[f"{variant}_s"] = seconds
            for method in args.methods:
                r_agent = metrics.loc[metrics.method == method, "r_agent"].mean()
                row[f"{variant}_{method}_r_agent"] = float(r_agent)
        rows.append(row)
        print(
            f"{name}: "
            + "; ".join(
                f"{m} R_agent {row[f'written_{m}_r_agent']:.1f} written / "
                f"{row[f'autograd_{m}_r_agent']:.1f} autograd"
                for m in args.methods
            )
            + f"; largest state difference {row['largest_state_difference_m']:.1e} m; "
            f"{row['written_s']:.1f} s written, {row['autograd_s']:.1f} s autograd "
            f"({row['autograd_s'] / row['written_s']:.2f}x)",
            flush=True,
        )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
