"""Scenarios and decentralised (value-guided) planning of N robots with one diffusion model.

Every robot samples from the same single-agent model with its own (start, goal); the R
repeats x N robots go through the sampler as one batch, so the cost is linear in N. Methods:
  baseline          no guidance;
  guided            Algorithm 1: mu_i + lambda Sigma_t grad_i V(X_t), re-inpainted each step;
  guided_clearance  the value guide plus a wall-clearance term from the maze SDF.
For each repeat every method starts from the same initial noise and draws the same noise at
every step (a paired comparison).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import pandas as pd
import pyarrow as pa
import torch
import yaml

from mrdiff.critic import AnyCritic
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.guidance import GuidanceConfig, JointGuide
from mrdiff.maze import Maze, load_maze, read_definition, shipped_definitions
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "shipped_scenarios",
    "Method",
    "METHODS",
    "scenario_from_dict",
    "PlanningConfig",
    "plan_scenario",
    "PLAN_SCHEMA",
    "TEST_SCENARIOS",
]

Method = Literal["baseline", "guided", "guided_clearance"]
METHODS: tuple[str, ...] = get_args(Method)

PLAN_SCHEMA = pa.schema(
    [("scenario", pa.string()), ("maze", pa.string()), ("method", pa.string())]
    + [("repeat", pa.int16()), ("agent", pa.int16()), ("t", pa.int16())]
    + [(c, pa.float32()) for c in ("x", "y", "vx", "vy", "goal_x", "goal_y", "plan_seconds")]
)
"""guided_plans (DESIGN section 3) plus the robot's goal and the method's planning time
per repeat (its batch's wall time / repeats), which metric_table reads."""


TEST_SCENARIOS = ("paper", "team8", "team16")
"""The shipped scenarios results are reported on; guidance is never chosen on them (their
validation variants are `convoy`, `convoy8` and `convoy16`, with `ring`)."""


class ScenarioError(ValueError):
    """A scenario is invalid; the message names the scenario, the robot and the point."""


@dataclass(frozen=True)
class Scenario:
    """N robots as a group: robot i goes from start + offsets[i] to goal + offsets[i]."""

    name: str
    start: tuple[float, float]
    """Group centroid at the start (m)."""
    goal: tuple[float, float]
    """Group centroid at the goal (m)."""
    offsets: tuple[tuple[float, float], ...]
    """Each robot's place relative to the centroid, the same at start and goal (m)."""
    maze: str = "paper"
    """Shipped maze name or path of a maze YAML file."""

    @property
    def n_robots(self) -> int:
        return len(self.offsets)

    def starts(self) -> np.ndarray:
        return np.asarray(self.start, dtype=float) + np.asarray(self.offsets, dtype=float)

    def goals(self) -> np.ndarray:
        return np.asarray(self.goal, dtype=float) + np.asarray(self.offsets, dtype=float)

    def validate(self, maze: Maze) -> None:
        """Every start and goal lies in free space with at least one robot radius of clearance."""
        if self.n_robots < 2:
            raise ScenarioError(
                f"scenario {self.name!r}: needs at least 2 robots, got {self.n_robots}"
            )
        for kind, points in (("start", self.starts()), ("goal", self.goals())):
            clearance = maze.sdf(points)
            for robot, (point, gap) in enumerate(zip(points, clearance, strict=True)):
                if gap < ROBOT_RADIUS:
                    raise ScenarioError(
                        f"scenario {self.name!r}: robot {robot}'s {kind} ({point[0]:.2f}, "
                        f"{point[1]:.2f}) is {gap:.3f} m from a wall in maze {maze.name!r}; it "
                        f"needs at least the robot radius {ROBOT_RADIUS} m of clearance"
                    )


def shipped_scenarios() -> list[str]:
    return shipped_definitions("scenarios")


def _pair(value, where: str) -> tuple[float, float]:
    ok = isinstance(value, list | tuple) and len(value) == 2
    if not ok or not all(isinstance(v, int | float) for v in value):
        raise ScenarioError(f"{where} must be [x, y] in metres, got {value!r}")
    return float(value[0]), float(value[1])


def scenario_from_dict(raw: dict, *, source: str = "<dict>") -> Scenario:
    keys = {"name", "maze", "start", "goal", "offsets"}
    if not isinstance(raw, dict) or set(raw) - keys or not {"start", "goal", "offsets"} <= set(raw):
        raise ScenarioError(
            f"{source}: a scenario is a mapping with keys start, goal, offsets (required) and "
            f"name, maze; got {raw!r}"
        )
    offsets = raw["offsets"]
    if not isinstance(offsets, list) or not offsets:
        raise ScenarioError(f"{source}: offsets must be a list of [x, y], got {offsets!r}")
    return Scenario(
        name=str(raw.get("name", Path(source).stem)),
        start=_pair(raw["start"], f"{source}: start"),
        goal=_pair(raw["goal"], f"{source}: goal"),
        offsets=tuple(_pair(o, f"{source}: offset {i}") for i, o in enumerate(offsets)),
        maze=str(raw.get("maze", "paper")),
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (``"paper"``, ``"ring"``) or a scenario YAML file by path."""
    text, source = read_definition(name_or_path, "scenarios", kind="scenario", error=ScenarioError)
    return scenario_from_dict(yaml.safe_load(text), source=source)


@dataclass(frozen=True)
class PlanningConfig:
    """The guided_plans stage; defaults are the paper profile."""

    methods: tuple[Method, ...] = METHODS
    repeats: int = 10
    """Independent joint plans per method (the paper's 10)."""
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    """Settings of `guided` and `guided_clearance`; its clearance_scale must stay 0 (the
    wall term's weight is `clearance_scale` below, applied to `guided_clearance` only)."""
    clearance_scale: float = 0.001
    """Weight of the clearance term in `guided_clearance` (which uses guidance otherwise);
    in the clean space a weight of 0.3 already makes plans zig-zag (docs/decisions.md)."""
    seed: int = 0
    torch_threads: int = 2

    def __post_init__(self) -> None:
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            raise ValueError(f"methods must be a non-empty subset of {METHODS}, got {self.methods}")
        if self.repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {self.repeats}")
        if self.clearance_scale < 0:
            raise ValueError(f"clearance_scale must be >= 0, got {self.clearance_scale}")
        if self.guidance.clearance_scale != 0:
            raise ValueError(
                f"guidance.clearance_scale = {self.guidance.clearance_scale} would be ignored: "
                "set PlanningConfig.clearance_scale, the weight of the wall term in "
                "guided_clearance (guided never uses one)"
            )

    def guide_config(self, method: str) -> GuidanceConfig | None:
        if method == "baseline":
            return None
        clearance = self.clearance_scale if method == "guided_clearance" else 0.0
        return dataclasses.replace(self.guidance, clearance_scale=clearance)


def plan_scenario(
    model: TrajectoryDiffusion,
    critic: AnyCritic | None,
    scenario: Scenario,
    config: PlanningConfig,
    maze: Maze | None = None,
) -> pd.DataFrame:
    """Plans of every method for one scenario, as a PLAN_SCHEMA table."""
    maze = maze or load_maze(scenario.maze)
    scenario.validate(maze)
    n, repeats = scenario.n_robots, config.repeats
    starts = torch.as_tensor(np.tile(scenario.starts(), (repeats, 1)), dtype=torch.float32)
    goals = torch.as_tensor(np.tile(scenario.goals(), (repeats, 1)), dtype=torch.float32)
    noise = torch.randn(
        (repeats * n, model.length, model.state_dim),
        generator=torch.Generator().manual_seed(config.seed),
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    frames = []
    try:
        for method in config.methods:
            guide_config, guide = config.guide_config(method), None
            if guide_config is not None:
                guide = JointGuide(
                    model,
                    guide_config,
                    n_robots=n,
                    critic=critic,
                    target=torch.tensor(scenario.goal),
                    offsets=torch.tensor(scenario.offsets),
                    maze=maze,
                )
            begin = time.perf_counter()
            plans = model.sample(starts, goals, initial_noise=noise, seed=config.seed, guide=guide)
            seconds = (time.perf_counter() - begin) / repeats
            if not torch.isfinite(plans).all():
                raise ValueError(
                    f"scenario {scenario.name!r}, method {method!r}: the guided sampler diverged "
                    f"(non-finite plans) with {guide_config}; lower guidance_scale or "
                    "clearance_scale, or bound the guide term with max_gradient"
                )
            frames.append(_plan_frame(scenario, method, plans.numpy(), goals.numpy(), seconds))
    finally:
        torch.set_num_threads(threads)
    return pd.concat(frames, ignore_index=True)


def _plan_frame(scenario: Scenario, method: str, plans, goals, seconds: float) -> pd.DataFrame:
    batch, horizon, _ = plans.shape
    n = scenario.n_robots
    flat = plans.reshape(batch * horizon, -1)
    velocity = flat[:, 2:4] if flat.shape[1] >= 4 else np.zeros((len(flat), 2))
    frame = pd.DataFrame(
        {
            "scenario": scenario.name,
            "maze": scenario.maze,
            "method": method,
            "repeat": np.repeat(np.arange(batch) // n, horizon).astype(np.int16),
            "agent": np.repeat(np.arange(batch) % n, horizon).astype(np.int16),
            "t": np.tile(np.arange(horizon), batch).astype(np.int16),
            "x": flat[:, 0],
            "y": flat[:, 1],
            "vx": velocity[:, 0],
            "vy": velocity[:, 1],
            "goal_x": np.repeat(goals[:, 0], horizon),
            "goal_y": np.repeat(goals[:, 1], horizon),
            "plan_seconds": seconds,
        }
    )
    return pa.Table.from_pandas(frame, schema=PLAN_SCHEMA, preserve_index=False).to_pandas()
