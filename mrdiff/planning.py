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
from mrdiff.metrics import interference
from mrdiff.sim.car import ROBOT_RADIUS
from mrdiff.stats import paired_comparison

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "shipped_scenarios",
    "Method",
    "METHODS",
    "joint_positions",
    "summarise",
    "paired_deltas",
    "scenario_from_dict",
    "PlanningConfig",
    "plan_scenario",
    "evaluate_plans",
    "PLAN_SCHEMA",
    "sweep_summary",
    "choose_guidance_scale",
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


def joint_positions(plans: pd.DataFrame) -> dict[tuple, np.ndarray]:
    """(scenario, method, repeat) -> positions [N, H, 2] from a guided_plans table."""
    out = {}
    ordered = plans.sort_values(["scenario", "method", "repeat", "agent", "t"])
    for key, group in ordered.groupby(["scenario", "method", "repeat"], sort=False):
        n, horizon = group.agent.nunique(), group.t.nunique()
        out[key] = group[["x", "y"]].to_numpy(float).reshape(n, horizon, 2)
    return out


def evaluate_plans(plans: pd.DataFrame) -> pd.DataFrame:
    """metric_table: one row per (scenario, method, repeat) with the interference metrics."""
    rows, mazes = [], {}
    firsts = plans[plans.t == 0].sort_values(["scenario", "method", "repeat", "agent"])
    by_key = {k: g for k, g in firsts.groupby(["scenario", "method", "repeat"], sort=False)}
    for (scenario, method, repeat), positions in joint_positions(plans).items():
        first = by_key[(scenario, method, repeat)]
        maze_name = first.maze.iloc[0]
        maze = mazes.setdefault(maze_name, load_maze(maze_name))
        goals = first[["goal_x", "goal_y"]].to_numpy(float)
        metrics = interference(positions, goals, maze)
        rows.append(
            {
                "scenario": scenario,
                "method": method,
                "repeat": int(repeat),
                **metrics,
                "plan_seconds": float(first.plan_seconds.iloc[0]),
            }
        )
    return pd.DataFrame(rows)


def summarise(metrics: pd.DataFrame) -> pd.DataFrame:
    """Mean and std per (scenario, method), with each rate's delta to that scenario's baseline
    (points), its relative change (delta / baseline) and the paired measures of
    `paired_deltas`."""
    columns = [
        "r_agent",
        "r_obs",
        "goal_error_m",
        "min_separation_m",
        "path_length_m",
        "in_wall_pct",
        "plan_seconds",
    ]
    summary = metrics.groupby(["scenario", "method"])[columns].agg(["mean", "std"])
    summary.columns = [f"{c}_{stat}" for c, stat in summary.columns]
    summary = summary.reset_index()
    for column in ("r_agent", "r_obs"):
        baseline = summary[summary.method == "baseline"].set_index("scenario")[f"{column}_mean"]
        reference = summary.scenario.map(baseline)
        summary[f"{column}_delta"] = summary[f"{column}_mean"] - reference
        # The relative change; NaN where the baseline's rate is 0.
        summary[f"{column}_relative"] = summary[f"{column}_delta"] / reference.where(reference > 0)
    return summary.merge(paired_deltas(metrics), on=["scenario", "method"], how="left")


PAIRED = ("r_agent", "r_obs", "path_length_m")
"""The metrics whose method-minus-baseline difference gets a paired confidence measure."""


def paired_deltas(metrics: pd.DataFrame, *, confidence: float = 0.95) -> pd.DataFrame:
    """Per (scenario, method) other than baseline: for each of PAIRED, the std of the
    per-repeat difference to the baseline of the same repeat (same noise), its bootstrap
    interval (`{m}_ci_low`, `{m}_ci_high`) and signed-rank p-value (`{m}_p`); empty columns
    where a scenario has no baseline or fewer than 2 shared repeats."""
    rows = []
    for (scenario, method), group in metrics.groupby(["scenario", "method"]):
        base = metrics[(metrics.scenario == scenario) & (metrics.method == "baseline")]
        pairs = group.merge(base, on="repeat", suffixes=("", "_base"))
        row = {"scenario": scenario, "method": method}
        if method != "baseline" and len(pairs) >= 2:
            for name in PAIRED:
                stats = paired_comparison(pairs[f"{name}_base"], pairs[name], confidence=confidence)
                row |= {
                    f"{name}_delta_std": stats["delta_std"],
                    f"{name}_ci_low": stats["ci_low"],
                    f"{name}_ci_high": stats["ci_high"],
                    f"{name}_p": stats["p_signed_rank"],
                }
        rows.append(row)
    columns = ["scenario", "method"] + [
        f"{name}_{stat}" for name in PAIRED for stat in ("delta_std", "ci_low", "ci_high", "p")
    ]
    return pd.DataFrame(rows).reindex(columns=columns)


def sweep_summary(metrics: pd.DataFrame) -> pd.DataFrame:
    """Mean and std of R_agent and R_obs per scenario and ``guidance_scale`` of a lambda
    sweep's metric rows, with each mean's delta to that scenario's lambda = 0 (no guidance:
    the baseline). Rows without a ``scenario`` column count as one scenario."""
    metrics = metrics.assign(scenario=metrics.get("scenario", "validation"))
    baselines = metrics[metrics.guidance_scale == 0].scenario.unique()
    missing = sorted(set(metrics.scenario) - set(baselines))
    if missing:
        raise ValueError(
            f"the sweep needs its lambda = 0 rows (the baseline) to take deltas; scenarios "
            f"{missing} have none"
        )
    grouped = metrics.groupby(["scenario", "guidance_scale"])[["r_agent", "r_obs"]]
    summary = grouped.agg(["mean", "std"])
    summary.columns = [f"{c}_{stat}" for c, stat in summary.columns]
    summary = summary.reset_index().sort_values(["scenario", "guidance_scale"], ignore_index=True)
    base = summary[summary.guidance_scale == 0].set_index("scenario")
    for rate in ("r_agent", "r_obs"):
        summary[f"{rate}_delta"] = summary[f"{rate}_mean"] - summary.scenario.map(
            base[f"{rate}_mean"]
        )
    return summary


def choose_guidance_scale(summary: pd.DataFrame, *, max_obs_rise: float) -> float:
    """The lambda with the largest mean R_agent drop over the sweep's scenarios among those
    that lower R_agent on every scenario with an R_obs rise within max_obs_rise points on
    every one (the criterion of docs/decisions.md); the smaller lambda on a tie; 0 when no
    lambda qualifies."""
    fine = (summary.r_obs_delta <= max_obs_rise) & (summary.r_agent_delta < 0)
    per_scale = summary.assign(fine=fine).groupby("guidance_scale")
    allowed = per_scale.fine.all()
    drops = per_scale.r_agent_delta.mean()[allowed]
    if drops.empty:
        return 0.0
    ranked = drops.reset_index().sort_values(["r_agent_delta", "guidance_scale"])
    return float(ranked.iloc[0].guidance_scale)
