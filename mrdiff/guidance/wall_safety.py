"""Single-robot plans that keep the body off the walls: the levers on the sampler.

The levers, each a field of `WallSafetyConfig` and each measured on the validation trips
(`benchmarks.studies.wall_safety`, docs/decisions.md "Wall-safe single-robot plans"):
- a wall cost on the last steps, in the clean space, with each state's shift clipped
  (`GuidanceConfig`'s clearance term and `max_gradient`, as MPD guides), its shift
  optionally passed through the model's smoothing prior;
- each predicted state near a wall projected out and the plan refitted, on the last steps;
- K candidates per robot sampled together, the best by `plan_validity` kept;
- resampling, from fresh noise, only the plans that are not yet valid, up to `attempts`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from mrdiff.bounds import Count, NonNegative, Positive, Share
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.diffusion.spline import fit_control_points
from mrdiff.envs.maze_nav import MazeNavConfig
from mrdiff.evaluation.metrics import max_plan_step, plan_quality
from mrdiff.evaluation.validity import (
    body_route_length,
    check_free_point,
    plan_validity,
    validity_summary,
)
from mrdiff.guidance import GuidanceConfig, JointGuide
from mrdiff.maze import Maze

__all__ = [
    "WallSafetyConfig",
    "candidate_score",
    "best_candidates",
    "sample_wall_safe",
    "held_out_trips",
    "held_out_quality",
    "held_out_validity",
]


@dataclass(frozen=True)
class WallSafetyConfig:
    """How single-robot plans are kept off the walls. Defaults: the levers chosen on the
    validation trips (docs/decisions.md, "Wall-safe single-robot plans"); WallSafetyConfig(
    clearance_scale=0, attempts=1) is the plain sampler."""

    clearance_scale: NonNegative = 0.003
    """Weight of the wall cost -sum_t max(margin - sdf(p_t), 0)^2 on the predicted clean plan
    (0: off)."""
    clearance_margin: Positive = 0.5
    """States closer than this to a wall (m) are pushed away."""
    clearance_cap: Positive | None = None
    """Cap of each state's shortfall, in margins (None: uncapped: a state deep in a wall is
    pushed too, where a cap of 2 margins left it)."""
    window: Share = 0.25
    """Share of the reverse steps, the last ones, that the wall cost acts on."""
    max_gradient: Positive | None = None
    """Clip each state's shift to this norm (normalised units); None: off."""
    smooth_shift: bool = False
    """Pass the wall cost's shift of each predicted clean plan through the model's smoothing
    prior too (the linear map it applies to the network's prediction), so that a push out of
    a wall is spread over the plan instead of making a jump; needs a model with smoothing."""
    projection_window: Share = 0.0
    """Share of the reverse steps, the last ones, on which each predicted state closer than
    clearance_margin to a wall is moved out along the wall distance's gradient and the plan
    refitted to the moved states (0: off)."""
    candidates: Count = 1
    """Samples per robot drawn together; the valid one with the most clearance is kept."""
    attempts: Count = 4
    """Samples per robot in all, counting the first: the plans not yet valid are sampled
    again from fresh noise until valid or out of attempts."""
    max_route_ratio: Positive | None = None
    """A plan longer than this times the body's shortest route is not valid either (sampled
    again); None: no bound."""

    def __post_init__(self) -> None:
        if self.candidates < 1 or self.attempts < 1:
            raise ValueError(
                f"candidates and attempts must be >= 1, got {self.candidates}, {self.attempts}"
            )
        if self.max_route_ratio is not None and self.max_route_ratio < 1:
            raise ValueError(
                f"max_route_ratio must be >= 1 (no plan is shorter than the shortest route) or "
                f"None, got {self.max_route_ratio}"
            )
        if not 0.0 <= self.projection_window <= 1.0:
            raise ValueError(f"projection_window must be in [0, 1], got {self.projection_window}")
        # The guide's own checks (scale >= 0, window in [0, 1], max_gradient > 0) apply.
        self.guidance()

    def guidance(self) -> GuidanceConfig:
        """The guide this config's wall cost is: no value term, the clearance term alone."""
        return GuidanceConfig(
            scale=0.0,
            window=self.window,
            max_gradient=self.max_gradient,
            space="clean",
            clearance_scale=self.clearance_scale,
            clearance_margin=self.clearance_margin,
            clearance_cap=self.clearance_cap,
        )


class FreeSpaceProjection:
    """A clean-space guide: on the steps t < window * T, each state of the predicted clean
    plan closer than `margin` to a wall is moved out along the wall distance's gradient (a few
    Newton steps on sdf = margin), and the guide's shift is the least-squares refit of the plan
    to the moved states (the spline's control points, or the states themselves)."""

    space = "clean"

    def __init__(self, model: TrajectoryDiffusion, maze: Maze, *, margin: float, window: float):
        self.model, self.maze, self.margin = model, maze, margin
        self.below = round(window * model.config.n_steps)
        self.low, self.high = model.low[:2], model.high[:2]

    def __call__(self, x0: torch.Tensor, t: int) -> torch.Tensor:
        if t >= self.below:
            return torch.zeros_like(x0)
        model = self.model
        points = model.states(x0.detach())[..., :2]
        for _ in range(3):
            points = points.detach().requires_grad_(True)
            distance = self.maze.sdf_torch(points)
            (direction,) = torch.autograd.grad(distance.sum(), points)
            push = (self.margin - distance).clamp(min=0.0)
            points = points.detach() + push.detach()[..., None] * direction
        if model.basis is not None:
            points = fit_control_points(
                model.basis, points, start_points=model.rest_rows, goal_points=model.goal_rows
            )
        shift = torch.zeros_like(x0)
        shift[..., :2] = 2 * (points - self.low) / (self.high - self.low) - 1 - x0[..., :2]
        return shift


class _SmoothedShift:
    """A clean-space guide whose shift of the positions goes through `smoother` [L, L]."""

    space = "clean"

    def __init__(self, guide, smoother: torch.Tensor):
        self.guide, self.smoother = guide, smoother

    def __call__(self, x0: torch.Tensor, t: int) -> torch.Tensor:
        shift = self.guide(x0, t)
        shift[..., :2] = self.smoother @ shift[..., :2]
        return shift


class _Chained:
    """Clean-space guides applied one after the other, each to the plan the last one left."""

    space = "clean"

    def __init__(self, *guides):
        self.guides = guides

    def __call__(self, x0: torch.Tensor, t: int) -> torch.Tensor:
        start = x0
        for guide in self.guides:
            x0 = x0 + guide(x0, t)
        return x0 - start


def candidate_score(validity: dict) -> np.ndarray:
    """A plan's rank among samples of its trip: valid first, then the most clearance."""
    return validity["clearance_m"] + np.where(validity["valid"], 1e3, 0.0)


def best_candidates(validity: dict, rows: int, k: int) -> np.ndarray:
    """Index into [rows * k] of each row's best candidate (`candidate_score`)."""
    return (candidate_score(validity).reshape(k, rows).argmax(axis=0) * rows) + np.arange(rows)


def sample_wall_safe(
    model: TrajectoryDiffusion,
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    config: WallSafetyConfig,
    *,
    seed: int = 0,
    steps: int | None = None,
    dynamics=None,
) -> tuple[np.ndarray, dict]:
    """Plans [B, H, state] (physical units) from starts to goals [B, 2], and their
    `plan_validity` (with `attempt` [B], the sample each plan was found on, and `seconds`,
    the wall time of the whole batch). A trip whose samples are all invalid keeps its best
    (most clearance)."""
    starts, goals = np.asarray(starts, dtype=float), np.asarray(goals, dtype=float)
    for kind, points in (("start", starts), ("goal", goals)):
        for robot, point in enumerate(points):  # refused before any sample is drawn
            check_free_point(maze, point, what=f"robot {robot}'s {kind}")
    rows, k = len(starts), config.candidates
    guidance = config.guidance()
    guides = [] if guidance.idle else [JointGuide(model, guidance, n_robots=1, maze=maze)]
    if config.smooth_shift and guides:
        if model.smoother is None:
            raise ValueError("smooth_shift needs a model with a smoothing prior (smoothing > 0)")
        guides[0] = _SmoothedShift(guides[0], model.smoother)
    if config.projection_window > 0:
        guides.append(
            FreeSpaceProjection(
                model, maze, margin=config.clearance_margin, window=config.projection_window
            )
        )
    guide = None if not guides else guides[0] if len(guides) == 1 else _Chained(*guides)
    begin = time.perf_counter()
    plans = np.empty((rows, model.horizon, model.state_dim))
    attempt = np.zeros(rows, dtype=int)
    pending = np.arange(rows)
    route = body_route_length(maze, starts, goals)  # the same for every attempt
    best_score = np.full(rows, -np.inf)
    bounds = {"dynamics": dynamics, "max_route_ratio": config.max_route_ratio}
    for number in range(config.attempts):
        # Attempt k's noise has its own seed, derived from (seed, k).
        draw = int(np.random.SeedSequence([seed, number]).generate_state(1)[0])
        s, g = np.tile(starts[pending], (k, 1)), np.tile(goals[pending], (k, 1))
        fresh = model.sample(
            torch.as_tensor(s, dtype=torch.float32),
            torch.as_tensor(g, dtype=torch.float32),
            seed=draw,
            guide=guide,
            steps=steps,
        ).numpy()
        checked = plan_validity(
            fresh[..., :2], s, g, maze, route=np.tile(route[pending], k), **bounds
        )
        keep = best_candidates(checked, len(pending), k)
        # A later sample replaces an earlier one only when it is better (none is valid yet).
        score = candidate_score(checked)[keep]
        better = score > best_score[pending]
        plans[pending[better]] = fresh[keep[better]]
        attempt[pending[better]] = number + 1
        best_score[pending[better]] = score[better]
        pending = pending[~checked["valid"][keep]]
        if not len(pending):
            break
    validity = plan_validity(plans[..., :2], starts, goals, maze, route=route, **bounds)
    validity["attempt"] = attempt
    validity["seconds"] = time.perf_counter() - begin
    return plans, validity


def held_out_trips(maze: Maze, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n start/goal pairs of the maze-navigation task (its clearance and route bounds), not
    training pairs: the plan-quality check's trips."""
    return MazeNavConfig().sample_pairs(maze, n, np.random.default_rng(seed))


def held_out_quality(model, maze: Maze, n: int, seed: int) -> tuple[dict, tuple]:
    """`plan_quality` of the plain DDPM sampler's plans for `held_out_trips`: the model's own
    figures, and (plans, starts, goals)."""
    starts, goals = held_out_trips(maze, n, seed)
    plans = model.sample(torch.as_tensor(starts), torch.as_tensor(goals), seed=seed).numpy()
    quality = plan_quality(plans[..., :2], starts, goals, maze, max_step=max_plan_step())
    return quality, (plans, starts, goals)


def held_out_validity(
    model: TrajectoryDiffusion,
    maze: Maze,
    starts: np.ndarray,
    goals: np.ndarray,
    config: WallSafetyConfig,
    *,
    seed: int,
    max_step: float,
    dynamics=None,
) -> tuple[dict[str, float], np.ndarray]:
    """The plan quality (`plan_quality`) and validity summary (`validity_summary`) of the
    plans this sampler makes for held-out trips, and the plans [B, H, state]."""
    plans, validity = sample_wall_safe(
        model, starts, goals, maze, config, seed=seed, dynamics=dynamics
    )
    quality = plan_quality(plans[..., :2], starts, goals, maze, max_step=max_step)
    summary = validity_summary(validity)
    return {
        **quality,
        **summary,
        "mean_samples": float(validity["attempt"].mean()),
        "seconds_per_plan": validity["seconds"] / len(starts),
    }, plans
