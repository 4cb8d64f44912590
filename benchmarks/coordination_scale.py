"""Collision-free joint plans and plan time against the team size N, for every method.

On the latest diffusion_checkpoint and mappo_critic of the mrdiff home (`make run`; the
critic must be the set critic). For each N a team on a `--spacing` m grid crosses the paper
maze from (-10, -10) to (10, 10) along the shared route, with the profile's settings
(configs/paper.yaml's guided_plans). Per N and method: the share of collision-free joint
plans over --repeats plans from independent noise (one batch) with its 95 % Wilson interval,
the seconds per plan of that batch, and the seconds of one joint plan alone (--repeats 1,
the median of --runs, after a warm-up).

Run: MRDIFF_HOME=.mrdiff .venv/bin/python benchmarks/coordination_scale.py
     [--sizes 2 4 8 16 32] [--methods ...] [--repeats 10] [--runs 1] [--spacing 1.2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import dagster as dg
import yaml

from mrdiff.critic import critic_from_state
from mrdiff.diffusion.model import from_checkpoint
from mrdiff.envs.formation import grid_offsets
from mrdiff.evaluation import evaluate_plans, success_rates
from mrdiff.planning import METHODS, Scenario, plan_scenario
from pipeline.assets.planning import GuidedPlansConfig
from pipeline.storage import load_latest

PROFILE = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"


def team(n: int, spacing: float) -> Scenario:
    offsets = tuple(tuple(float(v) for v in o) for o in grid_offsets(n, spacing=spacing))
    return Scenario(name=f"grid{n}", start=(-10.0, -10.0), goal=(10.0, 10.0), offsets=offsets)


def profile_config(methods: list[str]):
    """The paper profile's planning config, with the given methods."""
    raw = yaml.safe_load(PROFILE.read_text())["ops"]["guided_plans"]["config"]
    return GuidedPlansConfig(**{**raw, "methods": methods}).to_library()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--spacing", type=float, default=1.2)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    with dg.DagsterInstance.get() as instance:
        model = from_checkpoint(load_latest(instance, "diffusion_checkpoint"))
        critic = critic_from_state(load_latest(instance, "mappo_critic"))
    base = profile_config(args.methods)
    rows = []
    for n in args.sizes:
        scenario = team(n, args.spacing)
        batch = dataclasses.replace(
            base, repeats=args.repeats, success_repeats=args.repeats, seed=args.seed
        )
        plans = plan_scenario(model, critic, scenario, batch)
        metrics = evaluate_plans(plans)
        rates = success_rates(metrics).set_index("method")
        per_plan = metrics.groupby("method").plan_seconds.mean()
        for method in args.methods:
            alone = dataclasses.replace(
                base, methods=(method,), repeats=1, success_repeats=1, seed=args.seed
            )
            plan_scenario(model, critic, scenario, alone)  # warm-up
            seconds = []
            for _ in range(args.runs):
                begin = time.perf_counter()
                plan_scenario(model, critic, scenario, alone)
                seconds.append(time.perf_counter() - begin)
            rate = rates.loc[method]
            rows.append(
                {
                    "n": n,
                    "method": method,
                    "success": float(rate.success),
                    "low": float(rate.success_low),
                    "high": float(rate.success_high),
                    "batch_s_per_plan": float(per_plan[method]),
                    "one_plan_s": statistics.median(seconds),
                }
            )
            r = rows[-1]
            print(
                f"N {n:>2} {method:>22}: collision-free {100 * r['success']:5.1f} % "
                f"[{100 * r['low']:.0f}, {100 * r['high']:.0f}] of {args.repeats}, "
                f"{r['batch_s_per_plan']:.2f} s a plan in the batch, one plan alone "
                f"{r['one_plan_s']:.2f} s",
                flush=True,
            )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
