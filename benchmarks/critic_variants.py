"""MAPPO critics side by side as guides, on the validation scenarios: which drop is larger?

With the latest diffusion_checkpoint of the mrdiff home and each critic of --critics (a
stored mappo_critic dict, as `benchmarks/mappo_variants.py` writes them; `home` is the
home's latest mappo_critic), plans --repeats joint plans of guided, and once those of the
baseline, on each of --scenarios (validation scenarios only: the test scenarios paper,
team8 and team16 are refused) with the paper profile's settings, one sample a plan, the
same noise for every critic. Prints per scenario and critic: R_agent and R_obs of guided
(%), the guided drop against the baseline of the same repeat, and how each critic's drop
differs from the first critic's, paired by repeat, with its 95 % bootstrap interval
(negative: a larger drop). The last line printed is one JSON object.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python benchmarks/critic_variants.py
     --critics home mappo_variants/four.pt [--scenarios ring convoy convoy8 convoy16]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import dagster as dg
import torch

from mrdiff.critic import critic_from_state
from mrdiff.diffusion.model import from_checkpoint
from mrdiff.evaluation import evaluate_plans
from mrdiff.planning import load_scenario, plan_scenario
from mrdiff.stats import paired_comparison
from pipeline.storage import load_latest

sys.path.insert(0, str(Path(__file__).parent))  # the sibling benchmarks' helpers
from coordination_scale import batch_config, profile_config  # noqa: E402
from sampling_steps import VALIDATION  # noqa: E402

METHODS = ["baseline", "guided"]


def load_critics(names: list[str], instance: dg.DagsterInstance) -> dict:
    critics = {}
    for name in names:
        if name == "home":
            stored = load_latest(instance, "mappo_critic")
        elif Path(name).is_file():
            stored = torch.load(name, weights_only=False)
        else:
            raise SystemExit(f"--critics {name!r} is neither 'home' nor a stored critic file")
        critics[name] = critic_from_state(stored)
    return critics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--critics", nargs="+", required=True)
    parser.add_argument("--scenarios", nargs="+", default=list(VALIDATION))
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    tested = [s for s in args.scenarios if s in ("paper", "team8", "team16")]
    if tested:
        parser.error(f"{tested} are test scenarios; compare critics on validation ones")
    with dg.DagsterInstance.get() as instance:
        model = from_checkpoint(load_latest(instance, "diffusion_checkpoint"))
        critics = load_critics(args.critics, instance)
    # Repeat r starts from the same noise whichever methods share the batch, so the baseline,
    # which no critic touches, is planned once per scenario.
    configs = {
        method: dataclasses.replace(
            batch_config(profile_config([method]), [method], args.repeats, 0), attempts=1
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
