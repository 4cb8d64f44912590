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

Run: MRDIFF_HOME=.mrdiff .venv/bin/python benchmarks/coordination_scale.py
     [--sizes 2 4 8 16 32 | --scenarios ring convoy convoy8 convoy16 block16] [--methods ...]
     [--repeats 10] [--alone] [--runs 1] [--spacing 1.2] [--seed 3] [--place-scale 0.003]
     [--attempts 3]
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
from mrdiff.evaluation import evaluate_plans, summarise
from mrdiff.planning import METHODS, Scenario, load_scenario, plan_scenario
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


def latest_models():
    """The diffusion model and the critic of the mrdiff home's latest materialisations."""
    with dg.DagsterInstance.get() as instance:
        model = from_checkpoint(load_latest(instance, "diffusion_checkpoint"))
        critic = critic_from_state(load_latest(instance, "mappo_critic"))
    return model, critic


def batch_config(base, methods, repeats: int, seed: int):
    """base with `repeats` plans of every method in one batch, from seed."""
    return dataclasses.replace(
        base,
        repeats=repeats,
        success_repeats=repeats,
        success_methods=tuple(methods),
        seed=seed,
    )


def add_attempts_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--attempts",
        type=int,
        help="samples per joint plan of every method until one is collision-free (default: "
        "the profile's, for its retried methods)",
    )


def with_attempts(config, attempts: int | None, methods):
    """config with every one of methods retried up to `attempts` samples (None: as is)."""
    if attempts is None:
        return config
    return dataclasses.replace(config, attempts=attempts, retried_methods=tuple(methods))


def one_plan_seconds(model, critic, scenario, base, method: str, args) -> float:
    """The median seconds of one joint plan alone, after a warm-up plan."""
    alone = dataclasses.replace(
        base, methods=(method,), repeats=1, success_repeats=1, seed=args.seed
    )
    plan_scenario(model, critic, scenario, alone)
    seconds = []
    for _ in range(args.runs):
        begin = time.perf_counter()
        plan_scenario(model, critic, scenario, alone)
        seconds.append(time.perf_counter() - begin)
    return statistics.median(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    base = with_attempts(profile_config(args.methods), args.attempts, args.methods)
    if args.place_scale is not None:
        base = dataclasses.replace(base, place_scale=args.place_scale)
    teams = (
        [load_scenario(name) for name in args.scenarios]
        if args.scenarios
        else [team(n, args.spacing) for n in args.sizes]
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
