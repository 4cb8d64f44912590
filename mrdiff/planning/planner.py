"""Decentralised planning of a scenario's N robots with one single-robot diffusion model.

Every robot samples from the same single-agent model with its own (start, goal); the R
repeats x N robots go through the sampler as one batch, so the cost is linear in N. For each
repeat every method (`mrdiff.planning.methods`) starts from the same initial noise and draws
the same noise at every step (a paired comparison). A joint plan of a retried method that
fails the strict criterion (`mrdiff.evaluation.success`) is sampled again from fresh noise, a
few times at most (`PlanningConfig.attempts`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import pandas as pd
import pyarrow as pa
import torch

from mrdiff.coordination.prioritized import prioritized_sample, priority_order
from mrdiff.coordination.retiming import RetimingConfig, retime
from mrdiff.critics.joint import CONTROL_PERIOD, AnyCritic
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.evaluation.success import FAILURE_REASONS, joint_success
from mrdiff.guidance import JointGuide
from mrdiff.maze import Maze, load_maze
from mrdiff.numerics import flush_subnormals, torch_threads
from mrdiff.planning.methods import METHOD_SPECS, PlanningConfig
from mrdiff.scenarios.scenario import Scenario, ScenarioError

__all__ = ["PLAN_SCHEMA", "check_methods_fit", "check_scenarios", "plan_scenario", "plan_scenarios"]

PLAN_SCHEMA = pa.schema(
    [("scenario", pa.string()), ("maze", pa.string()), ("method", pa.string())]
    + [("repeat", pa.int16()), ("agent", pa.int16()), ("t", pa.int16())]
    + [(c, pa.float32()) for c in ("x", "y", "vx", "vy", "goal_x", "goal_y", "plan_seconds")]
    + [("paired", pa.bool_()), ("attempt", pa.int16())]
)
"""guided_plans (docs/architecture.md, "Contract: guided_plans"): the plans plus the robot's
goal, the method's planning time of the repeat (its batch's wall time / repeats, plus the
time of the repeat's further attempts), which metric_table reads, whether the repeat is one
of the paired repeats (the first `repeats`) the rates are summarised over, and the attempt
that gave the plan (0: the first, from the repeat's paired noise; see
`PlanningConfig.attempts`)."""


def plan_scenarios(
    model: TrajectoryDiffusion,
    critic: AnyCritic | None,
    scenarios: list[Scenario],
    config: PlanningConfig,
    mazes: dict[str, Maze] | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> pd.DataFrame:
    """Plans of every method for each scenario, as one PLAN_SCHEMA table; progress(method,
    seconds per plan) after each method of each scenario. `mazes` maps a scenario's name to
    its maze (loaded from `scenario.maze` where absent).

    Every scenario is checked before the first plan is made: its starts and goals
    (`Scenario.validate`) and the methods and critic against its team (`check_methods_fit`),
    a ScenarioError naming the scenario otherwise; so is the config's step count."""
    mazes = check_scenarios(scenarios, config.methods, critic, mazes)
    model.sampling_times(config.sampling_steps)
    tables = [_plan_checked(model, critic, s, config, mazes[s.name], progress) for s in scenarios]
    return pd.concat(tables, ignore_index=True)


def plan_scenario(
    model: TrajectoryDiffusion,
    critic: AnyCritic | None,
    scenario: Scenario,
    config: PlanningConfig,
    maze: Maze | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> pd.DataFrame:
    """`plan_scenarios` of one scenario."""
    mazes = None if maze is None else {scenario.name: maze}
    return plan_scenarios(model, critic, [scenario], config, mazes, progress)


def check_scenarios(
    scenarios: list[Scenario],
    methods: tuple[str, ...],
    critic: AnyCritic | None = None,
    mazes: dict[str, Maze] | None = None,
) -> dict[str, Maze]:
    """Each scenario's maze (``mazes``' entry, else loaded from ``scenario.maze``), every
    scenario checked: distinct names, its starts and goals (`Scenario.validate`) and the
    methods and critic against its team (`check_methods_fit`); a ScenarioError (MazeError
    for a maze) naming the scenario otherwise."""
    names = [s.name for s in scenarios]
    if len(set(names)) < len(names):
        raise ScenarioError(f"scenario names must be distinct (they key the plans), got {names}")
    checked = {}
    for scenario in scenarios:
        maze = (mazes or {}).get(scenario.name) or load_maze(scenario.maze)
        scenario.validate(maze)
        check_methods_fit(scenario, methods, critic)
        checked[scenario.name] = maze
    return checked


def check_methods_fit(
    scenario: Scenario, methods: tuple[str, ...], critic: AnyCritic | None = None
) -> None:
    """Refuse the MAPPO-guided methods on a scenario whose robots have their own goals (the
    critic values a formation's places around one target, which such a problem has not), and
    on a team that `critic` cannot value (not checked when it is None)."""
    valued = [m for m in methods if METHOD_SPECS[m].value]
    if valued and not scenario.is_formation:
        raise ScenarioError(
            f"scenario {scenario.name!r} gives each robot its own goal, and methods {valued} "
            "guide by the MAPPO critic's value of a formation; plan it without them"
        )
    if valued and critic is not None:
        try:
            critic.check_team(scenario.n_robots)
        except ValueError as exc:
            raise ScenarioError(f"scenario {scenario.name!r}: {exc}") from None


def _plan_checked(model, critic, scenario, config, maze, progress) -> pd.DataFrame:
    """Plans of every method for one checked scenario, as a PLAN_SCHEMA table.

    Repeat r of every method starts from the same initial noise and draws the same noise at
    every step, however many repeats a method plans. Methods that differ only in their
    re-timing share one sample (their plan seconds include it)."""
    n = scenario.n_robots
    counts = {m: config.plans_of(m) for m in config.methods}
    # Row by row, the initial noise and then each step's: a row's noise is the same however
    # many rows are drawn.
    noise, step_noise = _noise(model, max(counts.values()) * n, config.seed)
    # A sampler and guide shared by several methods runs once, for the most plans any needs.
    needed: dict[tuple, int] = {}
    for method in config.methods:
        key = _sample_key(method, config)
        needed[key] = max(needed.get(key, 0), counts[method])
    frames, samples = [], {}
    flush_subnormals()
    with torch_threads(config.torch_threads):
        for method in config.methods:
            spec, key, repeats = METHOD_SPECS[method], _sample_key(method, config), counts[method]
            if key not in samples:
                size = needed[key] * n
                begin = time.perf_counter()
                plans = _sample(
                    model,
                    critic,
                    scenario,
                    maze,
                    method,
                    config,
                    noise[:size],
                    step_noise[:, :size],
                )
                if not torch.isfinite(plans).all():
                    raise ValueError(
                        f"scenario {scenario.name!r}, method {method!r}: the guided sampler "
                        f"diverged (non-finite plans) with {config.guide_config(method)}; "
                        "lower its weights, or bound the guide term with max_gradient"
                    )
                samples[key] = plans.numpy(), (time.perf_counter() - begin) / needed[key]
            plans, seconds = samples[key]
            plans = plans[: repeats * n]
            if spec.retiming is not None:
                begin = time.perf_counter()
                plans = _method_retimed(plans, n, method, config)
                seconds += (time.perf_counter() - begin) / repeats
            seconds, attempt = np.full(repeats, seconds), np.zeros(repeats, dtype=np.int16)
            if method in config.retried_methods:
                plans, attempt, seconds = _sample_again(
                    model, critic, scenario, maze, method, config, plans, attempt, seconds
                )
            goals = np.tile(scenario.goals(), (repeats, 1))
            frames.append(_plan_frame(scenario, method, plans, goals, seconds, attempt, config))
            if progress is not None:
                progress(method, float(seconds.mean()))
    return pd.concat(frames, ignore_index=True)


def _noise(model: TrajectoryDiffusion, rows: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The initial noise [rows, ...] and each step's [T, rows, ...]. Drawn row by row, the
    initial noise and then each step's: a row's noise is the same however many are drawn."""
    shape = (rows, 1 + model.config.n_steps, model.length, model.state_dim)
    drawn = torch.randn(shape, generator=torch.Generator().manual_seed(seed))
    return drawn[:, 0], drawn[:, 1:].transpose(0, 1)


def _sample_again(model, critic, scenario, maze, method, config, plans, attempt, seconds):
    """plans [R * N, H, state] with each joint plan that fails the strict criterion sampled
    again from fresh noise, up to `config.attempts` samples in all; a fresh sample replaces
    the kept one only when it fails later in the criterion's order (pair, wall, dynamics,
    goal) or passes. Each plan's attempt [R] is the kept sample's, its seconds [R] count
    every sample."""
    if config.attempts < 2:  # a single sample: nothing to judge here
        return plans, attempt, seconds
    n, plans = scenario.n_robots, plans.copy()
    goals = scenario.goals()
    best = len(FAILURE_REASONS)
    rank = [_rank(plans[r * n : (r + 1) * n], goals, maze, config) for r in range(len(attempt))]
    for number in range(1, config.attempts):
        pending = [r for r in range(len(attempt)) if rank[r] < best]
        if not pending:
            break
        begin = time.perf_counter()
        # Attempt k's noise has its own seed, derived from (seed, k) (torch's generator reads
        # only a seed's low 32 bits, so an offset above them would repeat it).
        seed = int(np.random.SeedSequence([config.seed, number]).generate_state(1)[0])
        noise, step_noise = _noise(model, (pending[-1] + 1) * n, seed)
        rows = np.concatenate([np.arange(r * n, (r + 1) * n) for r in pending])
        fresh = _sample(
            model, critic, scenario, maze, method, config, noise[rows], step_noise[:, rows]
        )
        fresh = _method_retimed(fresh.numpy(), n, method, config)
        share = (time.perf_counter() - begin) / len(pending)
        for k, r in enumerate(pending):
            joint = fresh[k * n : (k + 1) * n]
            better = _rank(joint, goals, maze, config)
            if better > rank[r]:
                plans[r * n : (r + 1) * n], rank[r], attempt[r] = joint, better, number
            seconds[r] += share
    return plans, attempt, seconds


def _rank(joint: np.ndarray, goals: np.ndarray, maze: Maze, config: PlanningConfig) -> int:
    """How far a joint plan [N, H, state] gets through the config's criterion (its time
    counted apart): len(FAILURE_REASONS) when it passes, else the index of its first failing
    reason (pair 0, wall 1, ...); -1 for a plan with NaN or inf."""
    positions = joint[..., :2]
    if not np.isfinite(positions).all():
        return -1
    verdict = joint_success(positions, goals, maze, criterion=config.criterion)
    return len(FAILURE_REASONS) if verdict["success"] else FAILURE_REASONS.index(verdict["failure"])


def _sample_key(method: str, config: PlanningConfig) -> tuple:
    return METHOD_SPECS[method].sampler, config.guide_config(method)


def _sample(model, critic, scenario, maze, method, config, noise, step_noise) -> torch.Tensor:
    """Plans [R * N, H, state] of the method's sampler and guide, from the given noise."""
    spec, guide_config = METHOD_SPECS[method], config.guide_config(method)
    repeats = len(noise) // scenario.n_robots
    starts = torch.as_tensor(np.tile(scenario.starts(), (repeats, 1)), dtype=torch.float32)
    goals = torch.as_tensor(np.tile(scenario.goals(), (repeats, 1)), dtype=torch.float32)
    if spec.sampler == "prioritized":
        return prioritized_sample(
            model,
            starts,
            goals,
            n_robots=scenario.n_robots,
            order=priority_order(scenario.starts(), scenario.group_goal()),
            guidance=guide_config,
            maze=maze,
            initial_noise=noise,
            step_noise=step_noise,
            steps=config.sampling_steps,
        )
    guide = None
    if guide_config is not None:
        guide = JointGuide(
            model,
            guide_config,
            n_robots=scenario.n_robots,
            critic=critic if guide_config.scale > 0 else None,
            target=torch.tensor(scenario.goal) if scenario.is_formation else None,
            offsets=torch.tensor(scenario.offsets) if scenario.is_formation else None,
            maze=maze,
            places=torch.tensor(np.stack([scenario.starts(), scenario.goals()], axis=1)),
        )
    return model.sample(
        starts,
        goals,
        initial_noise=noise,
        step_noise=step_noise,
        guide=guide,
        steps=config.sampling_steps,
    )


def _method_retimed(plans: np.ndarray, n: int, method: str, config: PlanningConfig):
    """plans re-timed as the method re-times them (unchanged when it does not)."""
    kind = METHOD_SPECS[method].retiming
    if kind is None:
        return plans
    return _retimed(plans, n, dataclasses.replace(config.retiming, kind=kind))


def _retimed(plans: np.ndarray, n: int, config: RetimingConfig) -> np.ndarray:
    """plans [R * N, H, state] with each repeat's joint plan re-timed along its paths; any
    velocity columns follow the new positions."""
    out = plans.copy()
    for start in range(0, len(plans), n):
        out[start : start + n, :, :2], _ = retime(plans[start : start + n, :, :2], config)
    if out.shape[-1] >= 4:
        out[..., 2:4] = np.gradient(out[..., :2], axis=1) / CONTROL_PERIOD
        out[:, 0, 2:4] = 0.0
    return out


def _plan_frame(
    scenario: Scenario, method: str, plans, goals, seconds, attempt, config: PlanningConfig
) -> pd.DataFrame:
    """PLAN_SCHEMA rows of a method's plans [R * N, H, state]; seconds and attempt [R]."""
    batch, horizon, _ = plans.shape
    n = scenario.n_robots
    repeat = np.repeat(np.arange(batch) // n, horizon).astype(np.int16)
    flat = plans.reshape(batch * horizon, -1)
    velocity = flat[:, 2:4] if flat.shape[1] >= 4 else np.zeros((len(flat), 2))
    frame = pd.DataFrame(
        {
            "scenario": scenario.name,
            "maze": scenario.maze,
            "method": method,
            "repeat": repeat,
            "agent": np.repeat(np.arange(batch) % n, horizon).astype(np.int16),
            "t": np.tile(np.arange(horizon), batch).astype(np.int16),
            "x": flat[:, 0],
            "y": flat[:, 1],
            "vx": velocity[:, 0],
            "vy": velocity[:, 1],
            "goal_x": np.repeat(goals[:, 0], horizon),
            "goal_y": np.repeat(goals[:, 1], horizon),
            "plan_seconds": np.asarray(seconds)[repeat],
            "paired": repeat < config.repeats,
            "attempt": np.asarray(attempt)[repeat],
        }
    )
    return pa.Table.from_pandas(frame, schema=PLAN_SCHEMA, preserve_index=False).to_pandas()
