"""Plans again what the mrdiff home's latest guided_plans holds, and compares to the bit.

A sampler change that should keep every plan (a faster network call, say) is checked on the
real models here: on the latest diffusion_checkpoint and mappo_critic of the home, it plans
--scenarios with the paper profile's guided_plans settings (the home must come from
`make run`), in one process as the stage does, and compares each method's plan states with
the stored ones. Prints per scenario and method whether they are equal to the bit, the
largest difference, and the seconds per plan then and now. The last line printed is one
JSON object.

Run: MRDIFF_HOME=<home> DAGSTER_HOME=<home>/dagster .venv/bin/python benchmarks/replan_stored.py
     [--scenarios paper team8]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import dagster as dg
import numpy as np

from mrdiff.planning import load_scenario, plan_scenario
from pipeline.storage import load_latest

sys.path.insert(0, str(Path(__file__).parent))  # the sibling benchmarks' helpers
from coordination_scale import latest_models, profile_config  # noqa: E402

COLUMNS = ["x", "y", "vx", "vy"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper", "team8"])
    args = parser.parse_args()
    model, critic = latest_models()
    with dg.DagsterInstance.get() as instance:
        stored = load_latest(instance, "guided_plans")
    methods = list(dict.fromkeys(stored.method))
    config = profile_config(methods)
    rows = []
    for name in args.scenarios:
        then = stored[stored.scenario == name]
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
