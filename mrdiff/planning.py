"""Scenarios and decentralised planning of N robots with one single-robot diffusion model.

Every robot samples from the same single-agent model with its own (start, goal); the R
repeats x N robots go through the sampler as one batch, so the cost is linear in N. Methods
(`METHOD_SPECS`):
  baseline          no guidance;
  guided            Algorithm 1, the MAPPO value guide (in the clean space);
  guided_clearance  the value guide plus a wall-clearance term from the maze SDF;
  collision_cost    analytic costs only: the separation between robots, the others' starts
                    and goals kept clear, and the wall term, guided as `guided` is: the
                    ablation of the learned critic;
  prioritized       robots sampled one after another, each guided away from the fixed plans
                    of those before it (MMD's prioritized planning);
  retimed           the baseline's paths, each robot delayed at its start, in priority order;
  *_profiled        a method's paths re-timed with a speed profile along each path, in
                    priority order (`mrdiff.coordination.retiming`); guided_profiled is
                    guided_clearance with the others' starts and goals kept clear.
For each repeat every method starts from the same initial noise and draws the same noise at
every step (a paired comparison). A joint plan of a retried method that fails the strict
criterion (`mrdiff.evaluation.success`) is sampled again from fresh noise, a few times at
most (`PlanningConfig.attempts`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import pandas as pd
import pyarrow as pa
import torch
import yaml

from mrdiff.coordination.prioritized import prioritized_sample, priority_order
from mrdiff.coordination.retiming import RetimingConfig, RetimingKind, retime
from mrdiff.critics.joint import CONTROL_PERIOD, AnyCritic
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.evaluation.success import FAILURE_REASONS, SuccessCriterion, joint_success
from mrdiff.evaluation.validity import check_free_point
from mrdiff.guidance import GuidanceConfig, JointGuide
from mrdiff.maze import Maze, load_maze, read_definition, shipped_definitions
from mrdiff.numerics import flush_subnormals, torch_threads
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = [
    "Scenario",
    "ScenarioError",
    "check_methods_fit",
    "load_scenario",
    "shipped_scenarios",
    "Method",
    "METHODS",
    "scenario_from_dict",
    "PlanningConfig",
    "MethodSpec",
    "METHOD_SPECS",
    "plan_scenario",
    "PLAN_SCHEMA",
    "BEST_METHOD",
    "TEST_SCENARIOS",
]

Method = Literal[
    "baseline",
    "guided",
    "guided_clearance",
    "collision_cost",
    "prioritized",
    "retimed",
    "profiled",
    "collision_cost_profiled",
    "guided_profiled",
]
METHODS: tuple[str, ...] = get_args(Method)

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


TEST_SCENARIOS = ("paper", "team8", "team16")
"""The shipped scenarios results are reported on; guidance is never chosen on them (their
validation variants are `convoy`, `convoy8` and `convoy16`, with `ring`)."""


class ScenarioError(ValueError):
    """A scenario is invalid; the message names the scenario, the robot and the point."""


@dataclass(frozen=True)
class Scenario:
    """N robots, each with its own start and goal (`robots`), or as a formation: robot i goes
    from start + offsets[i] to goal + offsets[i] (the paper's form, a shorthand)."""

    name: str
    start: tuple[float, float] | None = None
    """Formation: the group centroid at the start (m)."""
    goal: tuple[float, float] | None = None
    """Formation: the group centroid at the goal (m)."""
    offsets: tuple[tuple[float, float], ...] | None = None
    """Formation: each robot's place relative to the centroid, the same at start and goal (m)."""
    maze: str = "paper"
    """Shipped maze name or path of a maze YAML file."""
    robots: tuple[tuple[tuple[float, float], tuple[float, float]], ...] | None = None
    """Per-robot problems: each robot's (start, goal) (m); None for a formation."""

    def __post_init__(self) -> None:
        formation = (self.start, self.goal, self.offsets)
        if self.robots is None and any(part is None for part in formation):
            raise ScenarioError(
                f"scenario {self.name!r}: give robots (each its start and goal) or a formation "
                f"(start, goal and offsets)"
            )
        if self.robots is not None and any(part is not None for part in formation):
            raise ScenarioError(
                f"scenario {self.name!r}: give robots or a formation (start, goal, offsets), "
                "not both"
            )

    def definition(self) -> dict:
        """The scenario as a plain dict of the fields its form uses (a formation's has no
        `robots`, so its cache key does not depend on the per-robot form)."""
        unused = ("robots",) if self.is_formation else ("start", "goal", "offsets")
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in unused}

    @property
    def is_formation(self) -> bool:
        """Whether the robots keep places around a shared target (what the MAPPO critic
        values); False for per-robot problems."""
        return self.robots is None

    @property
    def n_robots(self) -> int:
        return len(self.offsets) if self.is_formation else len(self.robots)

    def starts(self) -> np.ndarray:
        if not self.is_formation:
            return np.array([start for start, _ in self.robots], dtype=float).reshape(-1, 2)
        return np.asarray(self.start, dtype=float) + np.asarray(self.offsets, dtype=float)

    def goals(self) -> np.ndarray:
        if not self.is_formation:
            return np.array([goal for _, goal in self.robots], dtype=float).reshape(-1, 2)
        return np.asarray(self.goal, dtype=float) + np.asarray(self.offsets, dtype=float)

    def group_goal(self) -> np.ndarray:
        """The formation's goal, or the centroid of the robots' goals."""
        return np.asarray(self.goal, dtype=float) if self.is_formation else self.goals().mean(0)

    def validate(self, maze: Maze) -> None:
        """Every start and goal lies in the arena with at least one robot radius of clearance
        to the walls, and two radii (rho_agent: bodies apart) from every other robot's start
        or goal of the same kind."""
        if self.n_robots < 2:
            raise ScenarioError(
                f"scenario {self.name!r}: needs at least 2 robots, got {self.n_robots}"
            )
        for kind, points in (("start", self.starts()), ("goal", self.goals())):
            for robot, point in enumerate(points):
                what = f"scenario {self.name!r}: robot {robot}'s {kind}"
                check_free_point(maze, point, what=what, error=ScenarioError)
            gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)
            gaps[np.diag_indices(len(points))] = np.inf
            i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
            if gaps[i, j] < 2 * ROBOT_RADIUS:
                i, j = sorted((int(i), int(j)))
                raise ScenarioError(
                    f"scenario {self.name!r}: robot {i}'s {kind} {points[i].tolist()} is "
                    f"{gaps[i, j]:.3f} m from robot {j}'s {points[j].tolist()}; bodies need "
                    f"{2 * ROBOT_RADIUS} m"
                )


def shipped_scenarios() -> list[str]:
    return shipped_definitions("scenarios")


def _pair(value, where: str) -> tuple[float, float]:
    ok = isinstance(value, list | tuple) and len(value) == 2
    if not ok or not all(isinstance(v, int | float) for v in value):
        raise ScenarioError(f"{where} must be [x, y] in metres, got {value!r}")
    return float(value[0]), float(value[1])


def _robot(value, where: str) -> tuple[tuple[float, float], tuple[float, float]]:
    if not isinstance(value, dict) or set(value) != {"start", "goal"}:
        raise ScenarioError(
            f"{where} must be a mapping {{start: [x, y], goal: [x, y]}}, got {value!r}"
        )
    return _pair(value["start"], f"{where}: start"), _pair(value["goal"], f"{where}: goal")


def scenario_from_dict(raw: dict, *, source: str = "<dict>") -> Scenario:
    """A scenario of either form: `robots: [{start: [x, y], goal: [x, y]}, ...]`, or the
    formation `start`, `goal`, `offsets`; both may name their `name` and `maze`."""
    keys = {"name", "maze", "start", "goal", "offsets", "robots"}
    formation = {"start", "goal", "offsets"}
    ok = isinstance(raw, dict) and not set(raw) - keys
    given = set(raw) & formation if ok else set()
    if not ok or (given if "robots" in raw else given != formation):
        raise ScenarioError(
            f"{source}: a scenario is a mapping with robots (a list of {{start, goal}}) or with "
            f"start, goal, offsets (a formation), and name, maze; got {raw!r}"
        )
    name, maze = str(raw.get("name", Path(source).stem)), str(raw.get("maze", "paper"))
    if "robots" in raw:
        robots = raw["robots"]
        if not isinstance(robots, list) or not robots:
            raise ScenarioError(
                f"{source}: robots must be a list of {{start, goal}}, got {robots!r}"
            )
        entries = tuple(_robot(r, f"{source}: robot {i}") for i, r in enumerate(robots))
        return Scenario(name=name, maze=maze, robots=entries)
    offsets = raw["offsets"]
    if not isinstance(offsets, list) or not offsets:
        raise ScenarioError(f"{source}: offsets must be a list of [x, y], got {offsets!r}")
    return Scenario(
        name=name,
        start=_pair(raw["start"], f"{source}: start"),
        goal=_pair(raw["goal"], f"{source}: goal"),
        offsets=tuple(_pair(o, f"{source}: offset {i}") for i, o in enumerate(offsets)),
        maze=maze,
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (``"paper"``, ``"ring"``) or a scenario YAML file by path."""
    text, source = read_definition(name_or_path, "scenarios", kind="scenario", error=ScenarioError)
    return scenario_from_dict(yaml.safe_load(text), source=source)


@dataclass(frozen=True)
class MethodSpec:
    """How a method plans: its sampler, the terms of its guide, and its re-timing."""

    sampler: Literal["joint", "prioritized"] = "joint"
    """"joint": every robot in one batch; "prioritized": one robot after another."""
    value: bool = False
    """The MAPPO value term (weight guidance.scale)."""
    clearance: bool = False
    """The wall-clearance term (weight clearance_scale)."""
    separation: bool = False
    """The analytic separation term (weight separation_scale)."""
    places: bool = False
    """The term that keeps each robot off the others' starts and goals (weight place_scale)."""
    retiming: RetimingKind | None = None
    """Re-time the sampled plans along their paths (`mrdiff.coordination.retiming`)."""


METHOD_SPECS: dict[str, MethodSpec] = {
    "baseline": MethodSpec(),
    "guided": MethodSpec(value=True),
    "guided_clearance": MethodSpec(value=True, clearance=True),
    "collision_cost": MethodSpec(clearance=True, separation=True, places=True),
    "prioritized": MethodSpec(sampler="prioritized", clearance=True, separation=True),
    "retimed": MethodSpec(retiming="delay"),
    "profiled": MethodSpec(retiming="profile"),
    "collision_cost_profiled": MethodSpec(
        clearance=True, separation=True, places=True, retiming="profile"
    ),
    "guided_profiled": MethodSpec(value=True, clearance=True, places=True, retiming="profile"),
}
assert set(METHOD_SPECS) == set(METHODS)

BEST_METHOD: Method = "collision_cost_profiled"
"""The method the collision-free and execution checks hold to their targets: the one that
meets the most targets on the validation scenarios, collision-free within its attempts and
driven by the cars (docs/decisions.md, "Collision-free joint plans")."""


@dataclass(frozen=True)
class PlanningConfig:
    """The guided_plans stage; defaults are the paper profile."""

    methods: tuple[Method, ...] = METHODS
    repeats: int = 10
    """Paired joint plans per method (the paper's 10) that the interference rates and their
    paired intervals are taken over: the first `repeats` of the plans."""
    success_repeats: int = 50
    """Joint plans, from independent noise, that each of `success_methods` plans and its
    collision-free rate is taken over (>= repeats; ten give a rate in steps of 10 %)."""
    success_methods: tuple[Method, ...] = (
        "collision_cost",
        "collision_cost_profiled",
        "guided_profiled",
    )
    """Methods planned success_repeats times: the best method, collision_cost_profiled, its
    MAPPO-guided counterpart, and collision_cost (which shares its samples); the others plan
    `repeats` joint plans (the MAPPO-guided samplers are the costly ones at 16 robots,
    docs/decisions.md, "Collision-free joint plans")."""
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    """Settings of the guides; its clearance_scale and separation_scale must stay 0 (the
    terms' weights are `clearance_scale` and `separation_scale` below, applied to the
    methods that use them)."""
    clearance_scale: float = 0.001
    """Weight of the clearance term in the methods that have one; in the clean space large
    weights make plans zig-zag (docs/decisions.md, "The guided drop")."""
    separation_scale: float = 0.001
    """Weight of the separation cost in the methods that have one (chosen on `convoy16`;
    more pushes robots into walls, docs/decisions.md, "Collision-free joint plans")."""
    separation_clearance_scale: float = 0.003
    """Weight of the wall term in the methods with the separation cost: pushed apart, robots
    reach walls the value guide leaves alone, so it is above clearance_scale (chosen on
    `convoy16`, docs/decisions.md, "Collision-free joint plans")."""
    place_scale: float = 0.003
    """Weight of the term that keeps robots off the others' starts and goals, in the methods
    that have one (chosen on `block16` and `convoy16`, docs/decisions.md, "Collision-free
    joint plans")."""
    attempts: int = 3
    """Samples a joint plan of `retried_methods` may take: a plan that fails the strict
    criterion (`mrdiff.evaluation.success.joint_success`: pairs, walls by body, the car's
    limits, goal) is sampled again from fresh noise, up to this many samples in all, and the
    sample that gets furthest through the criterion is kept (the earliest of equals); its
    plan seconds count every attempt (MMD scores a trial by the plan found within its time
    limit). 1: a single sample."""
    criterion: SuccessCriterion = field(default_factory=SuccessCriterion)
    """What a retried joint plan must pass (`mrdiff.evaluation.success`; its time limit is
    not applied here: plan seconds count every attempt)."""
    retried_methods: tuple[Method, ...] = ("collision_cost_profiled",)
    """Methods whose joint plans are sampled again while they fail the criterion: the best method
    (the others' rates are their first sample's; a MAPPO-guided sample at 16 robots is
    costly, and the validation ranks by both, docs/decisions.md, "Collision-free joint plans")."""
    retiming: RetimingConfig = field(default_factory=RetimingConfig)
    """How the retimed and profiled methods re-time their plans (its kind is the method's)."""
    sampling_steps: int | None = None
    """DDPM steps a plan takes, evenly spaced over the model's n_steps with the schedule
    respaced to them (`TrajectoryDiffusion.sampling_times`); None: all n_steps (the paper's
    256). Fewer steps plan proportionally faster, and the guides act on fewer steps: the
    paper profile keeps all (docs/results.md, "Fewer sampling steps")."""
    seed: int = 0
    torch_threads: int = 2

    def __post_init__(self) -> None:
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            raise ValueError(f"methods must be a non-empty subset of {METHODS}, got {self.methods}")
        if self.repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {self.repeats}")
        outside = [m for m in self.success_methods if m not in METHODS]
        if outside:
            raise ValueError(f"success_methods must be of {METHODS}, got {outside}")
        outside = [m for m in self.retried_methods if m not in METHODS]
        if outside:
            raise ValueError(f"retried_methods must be of {METHODS}, got {outside}")
        if self.sampling_steps is not None and self.sampling_steps < 1:
            raise ValueError(
                f"sampling_steps must be >= 1 or None (all the model's steps), got "
                f"{self.sampling_steps}"
            )
        if self.attempts < 1:
            raise ValueError(f"attempts must be >= 1 (1: a single sample), got {self.attempts}")
        if self.success_repeats < self.repeats:
            raise ValueError(
                f"success_repeats must be >= repeats ({self.repeats}): the paired repeats are "
                f"the first of the success repeats; got {self.success_repeats}"
            )
        for name in (
            "clearance_scale",
            "separation_scale",
            "separation_clearance_scale",
            "place_scale",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
            if hasattr(self.guidance, name) and getattr(self.guidance, name) != 0:
                raise ValueError(
                    f"guidance.{name} = {getattr(self.guidance, name)} would be ignored: set "
                    f"PlanningConfig.{name}, the weight of that term in the methods that use it"
                )
        needs = [m for m in self.methods if METHOD_SPECS[m].separation]
        if needs and self.separation_scale == 0:
            raise ValueError(
                f"methods {needs} use the separation cost, but separation_scale is 0: set it "
                "positive or leave those methods out"
            )

    def plans_of(self, method: str) -> int:
        """How many joint plans the method plans."""
        return self.success_repeats if method in self.success_methods else self.repeats

    def guide_config(self, method: str) -> GuidanceConfig | None:
        """The method's guide, None when it has none."""
        spec = METHOD_SPECS[method]
        config = dataclasses.replace(
            self.guidance,
            scale=self.guidance.scale if spec.value else 0.0,
            clearance_scale=(
                0.0
                if not spec.clearance
                else self.separation_clearance_scale
                if spec.separation
                else self.clearance_scale
            ),
            separation_scale=self.separation_scale if spec.separation else 0.0,
            place_scale=self.place_scale if spec.places else 0.0,
        )
        return None if config.idle else config


def plan_scenario(
    model: TrajectoryDiffusion,
    critic: AnyCritic | None,
    scenario: Scenario,
    config: PlanningConfig,
    maze: Maze | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> pd.DataFrame:
    """Plans of every method for one scenario, as a PLAN_SCHEMA table; progress(method,
    seconds per plan) after each method.

    Repeat r of every method starts from the same initial noise and draws the same noise at
    every step, however many repeats a method plans. Methods that differ only in their
    re-timing share one sample (their plan seconds include it)."""
    maze = maze or load_maze(scenario.maze)
    scenario.validate(maze)
    check_methods_fit(scenario, config.methods)
    model.sampling_times(config.sampling_steps)  # a bad step count fails before any plan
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


def check_methods_fit(scenario: Scenario, methods: tuple[str, ...]) -> None:
    """Refuse the MAPPO-guided methods on a scenario whose robots have their own goals: the
    critic values a formation's places around one target, which such a problem has not."""
    valued = [m for m in methods if METHOD_SPECS[m].value]
    if valued and not scenario.is_formation:
        raise ScenarioError(
            f"scenario {scenario.name!r} gives each robot its own goal, and methods {valued} "
            "guide by the MAPPO critic's value of a formation; plan it without them"
        )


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
