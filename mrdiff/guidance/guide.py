"""The guide: a weighted sum of terms, and its gradient (or its ascent) in the sampler's space.

The sampler holds the plans of R repeats x N robots as one batch x_t [R * N, H, state] in
the model's normalised units (row r * N + i is robot i of repeat r). A guide returns the
term Algorithm 1 adds, scaled by Sigma_t in `NoiseSchedule.step`: the gradient of
sum_k w_k J_k(X), each term J_k a function of the joint plan in metres [R, N, H, 2] (taken
through `model.states`: the unnormaliser, and the spline when the model denoises control
points). With `space = "clean"` the guide is given the predicted clean plan tau_0(X_t)
instead, and its term shifts tau_0 (`NoiseSchedule.step`'s x0_guide). The terms, one module
each: value (the MAPPO critic), clearance (walls), separation (other robots), place (the
others' starts and goals).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

from mrdiff.critics.joint import AnyCritic
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.guidance.clearance import ClearanceTerm
from mrdiff.guidance.config import GuidanceConfig
from mrdiff.guidance.place import PlaceTerm
from mrdiff.guidance.separation import SeparationTerm
from mrdiff.guidance.value import ValueTerm
from mrdiff.maze import Maze

__all__ = ["Guide", "JointGuide", "Term", "clip_per_state"]

Term = Callable[[torch.Tensor], torch.Tensor]
"""term(plans, metres) -> a scalar the guide raises (a cost enters negated). A term whose
`acts_on` is "robots" is given every robot's plan alone, [R * N, H, 2]; any other the joint
plans, [R, N, H, 2]."""


def clip_per_state(gradient: torch.Tensor, max_norm: float | None) -> torch.Tensor:
    """Scale each state's gradient [..., H, state] down to at most max_norm (MPD's clip)."""
    if max_norm is None:
        return gradient
    norm = gradient.norm(dim=-1, keepdim=True)
    return gradient * (max_norm / norm.clamp_min(max_norm))


class Guide:
    """guide(x_t, t) for `TrajectoryDiffusion.sample`: the gradient of sum_k w_k J_k, its
    space, window, ascent and clip `config`'s (its weights are the terms' own)."""

    def __init__(
        self,
        model: TrajectoryDiffusion,
        config: GuidanceConfig,
        terms: Sequence[tuple[float, Term]],
        *,
        n_robots: int,
    ):
        self.model, self.config, self.n_robots = model, config, n_robots
        self.terms = [(weight, term) for weight, term in terms if weight > 0]
        self.guided_below = round(config.window * model.config.n_steps)

    @property
    def space(self) -> str:
        """Read by the sampler: which sample the guide is given (x_t or the clean plan)."""
        return self.config.space

    def objective(self, x: torch.Tensor) -> torch.Tensor:
        """sum_k w_k J_k of x [R * N, H, state], summed over repeats."""
        positions = self.model.states(x)[..., :2]
        joint = positions.reshape(-1, self.n_robots, *positions.shape[1:])  # [R, N, H, 2]
        total = x.new_zeros(())
        for weight, term in self.terms:
            plans = positions if getattr(term, "acts_on", "team") == "robots" else joint
            total = total + weight * term(plans)
        return total

    def __call__(self, x_t: torch.Tensor, t: int) -> torch.Tensor:
        """The guide term at step t of x_t, or of the predicted clean plan ("clean" space)."""
        if not self.terms or t >= self.guided_below:
            return torch.zeros_like(x_t)
        if len(x_t) % self.n_robots:
            raise ValueError(f"batch {len(x_t)} is not a multiple of {self.n_robots} robots")
        steps = self.config.ascent_steps
        start = x = x_t.detach()
        for _ in range(steps):
            x = x.requires_grad_(True)
            (gradient,) = torch.autograd.grad(self.objective(x), x)
            x = x.detach() + gradient / steps
        return clip_per_state(x - start, self.config.max_gradient)


class JointGuide(Guide):
    """The guide of `config`'s weights: separation, place, value and clearance terms, each
    present where its weight is positive (in that order, the order they are summed in)."""

    def __init__(
        self,
        model: TrajectoryDiffusion,
        config: GuidanceConfig,
        *,
        n_robots: int,
        critic: AnyCritic | None = None,
        target: torch.Tensor | None = None,
        offsets: torch.Tensor | None = None,
        maze: Maze | None = None,
        fixed: torch.Tensor | None = None,
        places: torch.Tensor | None = None,
    ):
        """fixed [R, K, H, 2]: plans (metres) of K robots per repeat that are already
        decided; the separation term keeps the guided robots away from them too. places
        [N, P, 2]: where each robot stands still (its start and goal, metres), which the
        place term keeps the other robots away from."""
        if config.scale > 0 and (critic is None or target is None or offsets is None):
            raise ValueError("value guidance (scale > 0) needs the critic, target and offsets")
        if config.clearance_scale > 0 and maze is None:
            raise ValueError("clearance guidance (clearance_scale > 0) needs the maze")
        if config.place_scale > 0 and (places is None or len(places) != n_robots):
            raise ValueError(
                f"the place term (place_scale > 0) needs places [{n_robots}, P, 2], one row "
                f"per robot; got {None if places is None else tuple(places.shape)}"
            )
        if critic is not None:
            critic.check_team(n_robots)
        terms: list[tuple[float, Term]] = []
        if config.separation_scale > 0:
            terms.append((config.separation_scale, SeparationTerm(config.separation_margin, fixed)))
        if config.place_scale > 0:
            terms.append((config.place_scale, PlaceTerm(places, config.place_margin)))
        if config.scale > 0:
            terms.append((config.scale, ValueTerm(critic, target, offsets)))
        if config.clearance_scale > 0:
            clearance = ClearanceTerm(maze, config.clearance_margin, config.clearance_cap)
            terms.append((config.clearance_scale, clearance))
        super().__init__(model, config, terms, n_robots=n_robots)
