"""Plans again what the mrdiff home's latest guided_plans holds, and compares to the bit.

A sampler change that should keep every plan (a faster network call, say) is checked on the
real models here: on the latest diffusion_checkpoint and mappo_critic of the home, it plans
--scenarios with the paper profile's guided_plans settings (the home must come from
`make run`), in one process as the stage does, and compares each method's plan states with
the stored ones. Prints per scenario and method whether they are equal to the bit, the
largest difference, and the seconds per plan then and now. The last line printed is one
JSON object.

Run: MRDIFF_HOME=<home> DAGSTER_HOME=<home>/dagster \\
     .venv/bin/python -m benchmarks.performance.replan_stored [--scenarios paper team8]
"""

from __future__ import annotations

import json

import numpy as np

from benchmarks.common import argument_parser, latest_models, planning_profile, stored
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario

COLUMNS = ["x", "y", "vx", "vy"]


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--scenarios", nargs="+", default=["paper", "team8"])
    args = parser.parse_args()
    model, critic = latest_models()
    then_plans = stored("guided_plans")
    methods = list(dict.fromkeys(then_plans.method))
    config = planning_profile(methods)
    rows = []
    for name in args.scenarios:
        then = then_plans[then_plans.scenario == name]
        if then.empty:
            parser.error(f"the stored guided_plans has no scenario {name!r}")
        now = plan_scenario(model, critic, load_scenario(name), config)
        for method in methods:
            old = then[then.method == method].sort_values(["repeat", "agent", "t"])
            new = now[now.method == method].sort_values(["repeat", "agent", "t"])
            a, b = old[COLUMNS].to_numpy(), new[COLUMNS].to_numpy()
            row = {
                "scenario": name,
                "method": method,
                "equal": bool(a.shape == b.shape and np.array_equal(a, b)),
                "largest_difference": float(np.abs(a - b).max()) if a.shape == b.shape else None,
                "seconds_then": float(old.plan_seconds.mean()),
                "seconds_now": float(new.plan_seconds.mean()),
            }
            rows.append(row)
            print(
                f"{name:>8} {method:>24}: equal {row['equal']!s:>5}, largest difference "
                f"{row['largest_difference']}, {row['seconds_then']:.2f} s/plan then, "
                f"{row['seconds_now']:.2f} now",
                flush=True,
            )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
