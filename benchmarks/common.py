"""What the benchmarks share: paths and the paper profile, the latest values of the mrdiff
home's store, the validation scenarios, timing, and the workloads several benchmarks run.

Torch, dagster and pipeline are imported by the functions that need them, so that a
benchmark that needs none of them (car_limits, the interference oracle) starts without
them. The store is the mrdiff home's ($MRDIFF_HOME, its Dagster instance at $DAGSTER_HOME or
$MRDIFF_HOME/dagster): `make run` fills it.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
"""The repository root, where `python -m benchmarks...` runs."""
PROFILE = ROOT / "configs" / "paper.yaml"
TRIPS = ROOT / "configs" / "trips.yaml"
HORIZON = 176
"""States of a plan in the paper profile (trajectories' horizon)."""
VALIDATION = ("ring", "convoy", "convoy8", "convoy16")
"""The validation scenarios settings are compared on (never the test scenarios)."""


# Arguments ---------------------------------------------------------------------------------


def argument_parser(doc: str) -> argparse.ArgumentParser:
    """A benchmark's argument parser, described by the first line of its docstring."""
    return argparse.ArgumentParser(description=doc.splitlines()[0])


def refuse_test_scenarios(parser: argparse.ArgumentParser, scenarios: Sequence[str], what: str):
    """Exit through parser.error when a test scenario (paper, team8, team16) is among
    scenarios: settings are `what` on validation scenarios only."""
    from mrdiff.scenarios.scenario import TEST_SCENARIOS

    tested = [s for s in scenarios if s in TEST_SCENARIOS]
    if tested:
        parser.error(f"{tested} are test scenarios; {what} on validation ones")


def add_attempts_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--attempts",
        type=int,
        help="samples per joint plan of every method until one is collision-free (default: "
        "the profile's, for its retried methods)",
    )


def module_command(module: str, *args) -> list[str]:
    """The command that runs benchmark `module` (its `__spec__.name`) in a fresh process,
    with args: the same interpreter, run from the same directory as this one."""
    return [sys.executable, "-m", module, *map(str, args)]


# The paper profile -------------------------------------------------------------------------


def profile_ops() -> dict:
    """Every op's config with configs/paper.yaml (the defaults, with the profile's values)."""
    from pipeline.profile import resolved

    return resolved(yaml.safe_load(PROFILE.read_text()))


def planning_profile(methods: Sequence[str]):
    """The paper profile's guided_plans settings as a PlanningConfig, with `methods`."""
    from pipeline.assets.planning import GuidedPlansConfig

    raw = profile_ops()["guided_plans"]["config"]
    return GuidedPlansConfig(**{**raw, "methods": list(methods)}).to_library()


def diffusion_profile():
    """The paper profile's DiffusionConfig, trajectories' horizon and trajectory count."""
    from pipeline.assets.diffusion import DiffusionStageConfig

    ops = profile_ops()
    model = DiffusionStageConfig(**ops["diffusion_checkpoint"]["config"]).to_library()
    data = ops["trajectories"]["config"]
    return model, data["horizon"], data["n_trajectories"]


def diffusion_stage():
    """The diffusion_checkpoint stage's defaults: `.to_library()` its DiffusionConfig,
    `.maze`, `.eval_pairs` and `.eval_seed` the plan-quality check's held-out pairs."""
    from pipeline.assets.diffusion import DiffusionStageConfig

    return DiffusionStageConfig()


def batch_config(base, methods: Sequence[str], repeats: int, seed: int):
    """base with `repeats` plans of every method in one batch, from seed."""
    return dataclasses.replace(
        base,
        repeats=repeats,
        success_repeats=repeats,
        success_methods=tuple(methods),
        seed=seed,
    )


def with_attempts(config, attempts: int | None, methods: Sequence[str]):
    """config with every one of methods retried up to `attempts` samples (None: as is)."""
    if attempts is None:
        return config
    return dataclasses.replace(config, attempts=attempts, retried_methods=tuple(methods))


# The store ---------------------------------------------------------------------------------


def stored(*assets: str):
    """The latest stored value of each asset, in order (of one asset: its value), from the
    instance at $DAGSTER_HOME, else at $MRDIFF_HOME/dagster as the Makefile sets it."""
    import dagster as dg

    from pipeline.home import dagster_home
    from pipeline.storage import load_latest

    os.environ.setdefault("DAGSTER_HOME", str(dagster_home()))
    with dg.DagsterInstance.get() as instance:
        values = tuple(load_latest(instance, asset) for asset in assets)
    return values[0] if len(values) == 1 else values


def stored_diffusion_model():
    """The home's latest diffusion model, torch on this machine's two threads."""
    import torch

    from mrdiff.diffusion.model import from_checkpoint

    torch.set_num_threads(2)
    return from_checkpoint(stored("diffusion_checkpoint"))


def first_problems(sets: Sequence[str], count: int, maze, split: str = "validation"):
    """(set name, index, problem) of the first `count` problems of each set named, of a split
    of configs/problems.yaml in its order; the machine and the split's seed are printed
    first."""
    from mrdiff.scenarios.problem_sets import problem_set, split_sets

    config = yaml.safe_load((ROOT / "configs" / "problems.yaml").read_text())[split]
    print(f"{cpu_name()}; split {split} (seed {config['seed']})", flush=True)
    for set_config in split_sets(config):
        if set_config.name in sets:
            for index, problem in enumerate(problem_set(set_config, maze)[:count]):
                yield set_config.name, index, problem


def latest_models():
    """The diffusion model and the critic of the latest diffusion_checkpoint and
    mappo_critic."""
    from mrdiff.critics.joint import critic_from_state
    from mrdiff.diffusion.model import from_checkpoint

    checkpoint, critic = stored("diffusion_checkpoint", "mappo_critic")
    return from_checkpoint(checkpoint), critic_from_state(critic)


def with_smoothing(checkpoint: dict, tau: float | None):
    """The stored diffusion model, sampling with smoothing tau (its weights unchanged;
    None: its own tau)."""
    from mrdiff.diffusion.model import from_checkpoint

    if tau is None:
        return from_checkpoint(checkpoint)
    return from_checkpoint({**checkpoint, "config": {**checkpoint["config"], "smoothing": tau}})


# Timing and the machine --------------------------------------------------------------------


def mean_seconds(fn: Callable[[], object], calls: int, warmup: int = 0) -> float:
    """Mean seconds of fn() over `calls` calls, after `warmup` untimed ones."""
    for _ in range(warmup):
        fn()
    begin = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - begin) / calls


def best_seconds(fn: Callable[[], object], calls: int, rounds: int = 3, warmup: int = 3) -> float:
    """The best over `rounds` of the mean seconds of fn() over `calls` calls."""
    for _ in range(warmup):
        fn()
    return min(mean_seconds(fn, calls) for _ in range(rounds))


def median_seconds(fn: Callable[[], object], runs: int, warmup: int = 1) -> float:
    """The median seconds of one fn() over `runs` calls, after `warmup` untimed ones."""
    for _ in range(warmup):
        fn()
    return statistics.median(mean_seconds(fn, 1) for _ in range(runs))


def cpu_name() -> str:
    """The CPU's model name (/proc/cpuinfo)."""
    cpuinfo = Path("/proc/cpuinfo")
    for line in cpuinfo.read_text().splitlines() if cpuinfo.exists() else []:
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


# Workloads more than one benchmark runs ----------------------------------------------------


def grid_team(n: int, spacing: float):
    """A team of n robots on a `spacing` m grid crossing the paper maze from (-10, -10) to
    (10, 10) along the shared route."""
    from mrdiff.envs.formation import grid_offsets
    from mrdiff.scenarios.scenario import Scenario

    offsets = tuple(tuple(float(v) for v in o) for o in grid_offsets(n, spacing=spacing))
    return Scenario(name=f"grid{n}", start=(-10.0, -10.0), goal=(10.0, 10.0), offsets=offsets)


def route_plans(
    scenario_name: str,
    repeats: int,
    methods: Sequence[str] = ("baseline", "guided", "guided_clearance"),
):
    """A guided_plans-like table: every robot of the scenario on its own smoothed shortest
    route, even in arc length over HORIZON states (the oracle's "span"), the same joint plan
    for every method and repeat."""
    import numpy as np
    import pandas as pd

    from mrdiff.evaluation.oracle import oracle_plans
    from mrdiff.maze import load_maze
    from mrdiff.scenarios.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    maze = load_maze(scenario.maze)
    joint = oracle_plans(maze, scenario.starts(), scenario.goals(), horizon=HORIZON, timing="span")
    frames = [
        pd.DataFrame(
            {
                "scenario": scenario.name,
                "maze": scenario.maze,
                "method": method,
                "repeat": repeat,
                "agent": agent,
                "t": np.arange(HORIZON),
                "x": path[:, 0],
                "y": path[:, 1],
                "goal_x": path[-1, 0],
                "goal_y": path[-1, 1],
            }
        )
        for method in methods
        for repeat in range(repeats)
        for agent, path in enumerate(joint)
    ]
    return pd.concat(frames, ignore_index=True)


def solo(plans):
    """Every robot's plan of a plan table as a joint plan of its own: one car per world."""
    alone = plans.copy()
    alone["scenario"] = alone.scenario + "/" + alone.agent.astype(str)
    alone["agent"] = 0
    return alone


def reference_neighbourhood(net, position, velocity, present):
    """The same [..., M, 32] features as SetValueNet._neighbourhood, differentiated by
    autograd (the critic's earlier code): what its written gradient is measured against."""
    import torch

    from mrdiff.critics.team import plain_neighbourhood

    others = present[..., None, :] * (1 - torch.eye(present.shape[-1], dtype=present.dtype))
    return plain_neighbourhood(position, velocity, others, net.centres)


def team_states(states: int, n: int):
    """Random team states of n robots spread over a few metres, as in a corridor: positions,
    velocities, presence, and the weights of a scalar of the 32 features."""
    import torch

    position = torch.randn(states, n, 2) * 2
    velocity = torch.randn(states, n, 2) * 0.5
    return position, velocity, torch.ones(states, n), torch.linspace(0, 1, 32)


def timed_features(features, position, velocity, present, weights, rounds: int):
    """Seconds of features(p, v, present) with its gradient (after a warm-up), and the last
    features and gradient."""
    import torch

    def run():
        p, v = position.clone().requires_grad_(True), velocity.clone().requires_grad_(True)
        out = features(p, v, present)
        return out.detach(), torch.autograd.grad((out * weights).sum(), [p, v])

    run()
    begin = time.perf_counter()
    for _ in range(rounds):
        result = run()
    return (time.perf_counter() - begin) / rounds, result


def short_mappo_config(rows: int):
    """The profile's MAPPO settings for `rows` rows, with a short evaluation."""
    from mrdiff.rl.mappo import MappoConfig

    config = MappoConfig()
    return dataclasses.replace(
        config,
        ppo=dataclasses.replace(config.ppo, total_steps=rows),
        eval_episodes=8,
        eval_team_sizes=(),
    )


def team16_plans(methods: Sequence[str], repeats: int, threads: int | None = None):
    """(seconds, plan table) of `repeats` plans of each of methods on team16 in one batch
    (attempts 1, the profile's settings, `threads` torch threads or the profile's), after a
    one-plan warm-up, on the latest diffusion_checkpoint and mappo_critic."""
    from mrdiff.planning.planner import plan_scenario
    from mrdiff.scenarios.scenario import load_scenario

    model, critic = latest_models()
    scenario = load_scenario("team16")
    config = batch_config(planning_profile(methods), methods, repeats, 0)
    config = dataclasses.replace(config, attempts=1)
    if threads is not None:
        config = dataclasses.replace(config, torch_threads=threads)
    plan_scenario(model, critic, scenario, batch_config(config, methods, 1, 0))  # warm-up
    begin = time.perf_counter()
    plans = plan_scenario(model, critic, scenario, config)
    return time.perf_counter() - begin, plans
