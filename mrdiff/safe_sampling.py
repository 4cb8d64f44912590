"""Single-robot plans that keep the body off the walls: the levers on the sampler.

Three levers, each a field of `WallSafetyConfig` and each measured on the validation trips
(`benchmarks/wall_safety.py`, docs/decisions.md "Wall-safe single-robot plans"):
- a wall cost on the last steps, in the clean space, with each state's shift clipped
  (`GuidanceConfig`'s clearance term and `max_gradient`, as MPD guides);
- K candidates per robot sampled together, the best by `plan_validity` kept;
- resampling, from fresh noise, only the plans that are not yet valid, up to `attempts`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.guidance import GuidanceConfig, JointGuide
from mrdiff.maze import Maze
from mrdiff.validity import check_free_point, plan_validity

__all__ = ["WallSafetyConfig", "sample_wall_safe"]


@dataclass(frozen=True)
class WallSafetyConfig:
    """How single-robot plans are kept off the walls; defaults: no lever (the plain sampler)."""

    clearance_scale: float = 0.0
    """Weight of the wall cost -sum_t max(margin - sdf(p_t), 0)^2 on the predicted clean plan
    (0: off)."""
    clearance_margin: float = 0.5
    """States closer than this to a wall (m) are pushed away."""
    window: float = 0.25
    """Share of the reverse steps, the last ones, that the wall cost acts on."""
    max_gradient: float | None = None
    """Clip each state's shift to this norm (normalised units); None: off."""
    candidates: int = 1
    """Samples per robot drawn together; the valid one with the most clearance is kept."""
    attempts: int = 1
    """Samples per robot in all, counting the first: the plans not yet valid are sampled
    again from fresh noise until valid or out of attempts."""

    def __post_init__(self) -> None:
        if self.candidates < 1 or self.attempts < 1:
            raise ValueError(
                f"candidates and attempts must be >= 1, got {self.candidates}, {self.attempts}"
            )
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
        )


def _best(validity: dict, rows: int, k: int) -> np.ndarray:
    """Index into [rows * k] of each row's best candidate: valid first, then most clearance."""
    score = validity["clearance_m"] + np.where(validity["valid"], 1e3, 0.0)
    return (score.reshape(k, rows).argmax(axis=0) * rows) + np.arange(rows)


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
    the wall time of the whole batch)."""
    starts, goals = np.asarray(starts, dtype=float), np.asarray(goals, dtype=float)
    for kind, points in (("start", starts), ("goal", goals)):
        for robot, point in enumerate(points):  # refused before any sample is drawn
            check_free_point(maze, point, what=f"robot {robot}'s {kind}")
    rows, k = len(starts), config.candidates
    guidance = config.guidance()
    guide = None if guidance.idle else JointGuide(model, guidance, n_robots=1, maze=maze)
    begin = time.perf_counter()
    plans = np.empty((rows, model.horizon, model.state_dim))
    attempt = np.zeros(rows, dtype=int)
    pending = np.arange(rows)
    validity = None
    for number in range(config.attempts):
        # Attempt k's noise has its own seed, derived from (seed, k).
        draw = int(np.random.SeedSequence([seed, number]).generate_state(1)[0])
        s = torch.as_tensor(np.tile(starts[pending], (k, 1)), dtype=torch.float32)
        g = torch.as_tensor(np.tile(goals[pending], (k, 1)), dtype=torch.float32)
        fresh = model.sample(s, g, seed=draw, guide=guide, steps=steps).numpy()
        checked = plan_validity(
            fresh[..., :2],
            np.tile(starts[pending], (k, 1)),
            np.tile(goals[pending], (k, 1)),
            maze,
            dynamics=dynamics,
            with_route=False,
        )
        keep = _best(checked, len(pending), k)
        plans[pending] = fresh[keep]
        attempt[pending] = number + 1
        still = ~checked["valid"][keep]
        pending = pending[still]
        if not len(pending):
            break
    validity = plan_validity(plans[..., :2], starts, goals, maze, dynamics=dynamics)
    validity["attempt"] = attempt
    validity["seconds"] = time.perf_counter() - begin
    return plans, validity
