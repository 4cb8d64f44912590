"""MAPPO critics side by side as guides, on the validation scenarios: which drop is larger?

With the latest diffusion_checkpoint of the mrdiff home and each critic of --critics (a
stored mappo_critic dict, as `benchmarks.studies.mappo_variants` writes them; `home` is the
home's latest mappo_critic), plans --repeats joint plans of guided, and once those of the
baseline, on each of --scenarios (validation scenarios only: the test scenarios paper,
team8 and team16 are refused) with the paper profile's settings, one sample a plan, the
same noise for every critic. Prints per scenario and critic: R_agent and R_obs of guided
(%), the guided drop against the baseline of the same repeat, and how each critic's drop
differs from the first critic's, paired by repeat, with its 95 % bootstrap interval
(negative: a larger drop). The last line printed is one JSON object.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python -m benchmarks.studies.critic_variants
     --critics home mappo_variants/four.pt [--scenarios ring convoy convoy8 convoy16]
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch

from benchmarks.common import (
    VALIDATION,
    argument_parser,
    batch_config,
    planning_profile,
    refuse_test_scenarios,
    stored,
)
from mrdiff.critics.joint import critic_from_state
from mrdiff.diffusion.model import from_checkpoint
from mrdiff.evaluation.plans import evaluate_plans
from mrdiff.evaluation.stats import paired_comparison
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario

METHODS = ["baseline", "guided"]


def load_critics(names: list[str]) -> dict:
    critics = {}
    for name in names:
        if name == "home":
            state = stored("mappo_critic")
        elif Path(name).is_file():
            state = torch.load(name, weights_only=False)
        else:
            raise SystemExit(f"--critics {name!r} is neither 'home' nor a stored critic file")
        critics[name] = critic_from_state(state)
    return critics


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--critics", nargs="+", required=True)
    parser.add_argument("--scenarios", nargs="+", default=list(VALIDATION))
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    refuse_test_scenarios(parser, args.scenarios, "compare critics")
    model = from_checkpoint(stored("diffusion_checkpoint"))
    critics = load_critics(args.critics)
    # Repeat r starts from the same noise whichever methods share the batch, so the baseline,
    # which no critic touches, is planned once per scenario.
    configs = {
        method: dataclasses.replace(
            batch_config(planning_profile([method]), [method], args.repeats, 0), attempts=1
        )
        for method in METHODS
    }
    rows = []
    for name in args.scenarios:
        scenario = load_scenario(name)

        def planned(method, critic, scenario=scenario):
            plans = plan_scenario(model, critic, scenario, configs[method])
            return evaluate_plans(plans).set_index("repeat").sort_index()

        baseline = planned("baseline", None)
        first = None
        for label, critic in critics.items():
            guided = planned("guided", critic)
            drop = (guided.r_agent - baseline.r_agent).to_numpy()
            row = {
                "scenario": name,
                "critic": label,
                "baseline_r_agent": float(baseline.r_agent.mean()),
                "r_agent": float(guided.r_agent.mean()),
                "r_obs": float(guided.r_obs.mean()),
                "r_obs_baseline": float(baseline.r_obs.mean()),
                "drop": float(drop.mean()),
            }
            text = ""
            if first is None:
                first = drop
            else:
                change = paired_comparison(first, drop)
                row["drop_change"] = change
                text = (
                    f"  change {change['delta_mean']:+5.1f}"
                    f" [{change['ci_low']:+.1f}, {change['ci_high']:+.1f}]"
                )
            rows.append(row)
            print(
                f"{name:>9} {label:>28}: baseline {row['baseline_r_agent']:5.1f} guided"
                f" {row['r_agent']:5.1f} %  drop {row['drop']:+6.1f}{text}  R_obs"
                f" {row['r_obs_baseline']:4.1f} -> {row['r_obs']:4.1f}",
                flush=True,
            )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
