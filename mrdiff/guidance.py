"""Guides for the diffusion sampler: the MAPPO value of the joint plan, wall clearance, and
the analytic separation cost between robots.

The sampler holds the plans of R repeats x N robots as one batch x_t [R * N, H, state] in
the model's normalised units (row r * N + i is robot i of repeat r). A guide returns the
term Algorithm 1 adds, scaled by Sigma_t in `NoiseSchedule.step`:
lambda * grad_i V(X_t), the gradient taken through `model.states` (the unnormaliser, and
the spline when the model denoises control points), so V sees metres. With
`space = "clean"` the guide is given the predicted clean plan tau_0(X_t) instead, and its
term shifts tau_0 (`NoiseSchedule.step`'s x0_guide).

V(X) = mean_t V_phi(joint_state(p_t, v_t, target, offsets)) (`mrdiff.critic.trajectory_value`,
the joint state the formation env's `state()` gives the critic in training). The clearance
term is the paper's open problem (its critic knows no walls): -sum_t s_t^2 with the shortfall
s_t = clamp(margin - sdf(p_t), 0, 2 margin) and the maze SDF the R_obs metric uses, so ascent
pushes states out of the walls' reach.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import torch

from mrdiff.coordination.separation import place_cost, separation_cost
from mrdiff.critic import AnyCritic, trajectory_value
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.maze import Maze

__all__ = ["GuidanceConfig", "GuidanceSpace", "JointGuide", "clip_per_state"]

GuidanceSpace = Literal["noisy", "clean"]


@dataclass(frozen=True)
class GuidanceConfig:
    """How the reverse process is steered; chosen on the validation scenarios `ring`,
    `convoy`, `convoy8` and `convoy16`, never on a test scenario (docs/decisions.md, "The
    guided drop" and "More robots: the set critic")."""

    scale: float = 0.005
    """lambda: weight of grad V in the guide term (chosen by `make sweep` on `ring`,
    `convoy`, `convoy8` and `convoy16` for the set critic, in the clean space; the noisy space
    needs ~1e3-1e4x more, as Sigma_t scales it)."""
    window: float = 0.25
    """Share of the reverse steps that are guided, the last (least noisy) ones, as MPD does:
    step t is guided when t < window * T (1: every step). In the clean space 0.1, 0.25 and 1
    give the same plans on `ring` and `convoy` (earlier shifts are denoised away), so 0.25
    saves three quarters of the guide's cost (docs/decisions.md)."""
    max_gradient: float | None = None
    """Clip each state's guide term to this norm (normalised units); None: off."""
    space: GuidanceSpace = "clean"
    """Where the guide acts. "noisy": Algorithm 1, grad V(X_t) of the noisy sample added to
    the mean as lambda Sigma_t grad V. "clean": V of the predicted clean plan tau_0(X_t),
    whose lambda grad V shifts tau_0 before the posterior mean: the critic sees plans like
    those it trained on, and the late steps, where Sigma_t is ~1e-4, still move the plan
    (docs/decisions.md, "The guided drop")."""
    ascent_steps: int = 4
    """"clean" space only: the shift of tau_0 is this many gradient steps of lambda / steps
    each, every one taken where the last one ended, so the wall term sees the plan the value
    term pushed (one step overshoots into walls it cannot see; docs/decisions.md)."""
    clearance_scale: float = 0.0
    """Weight of the wall-clearance term (0: value guidance only)."""
    clearance_margin: float = 0.5
    """States closer than this to a wall (m) are pushed away."""
    clearance_cap: float | None = 2.0
    """The wall term's shortfall is capped at this many margins, so that states deep in a
    wall or far outside the arena are not pulled (uncapped and unclipped, the pull made the
    sampler diverge); None: uncapped, for use with `max_gradient`."""
    separation_scale: float = 0.0
    """Weight of the analytic separation cost between robots (`mrdiff.coordination.
    separation`; 0: none). No critic: the ablation of the learned value."""
    separation_margin: float = 0.7
    """Pairs of states closer than this (m) are pushed apart (rho_agent is 0.508 m)."""
    place_scale: float = 0.0
    """Weight of the cost of passing near the other robots' starts and goals, where they
    stand still (`mrdiff.coordination.separation.place_cost`; 0: none)."""
    place_margin: float = 0.8
    """States closer than this (m) to another robot's start or goal are pushed away."""

    def __post_init__(self) -> None:
        labels = {
            "scale": "guidance scale lambda",
            "clearance_scale": "clearance_scale",
            "separation_scale": "separation_scale",
            "place_scale": "place_scale",
        }
        for name in labels:
            if getattr(self, name) < 0:
                raise ValueError(f"{labels[name]} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.window <= 1.0:
            raise ValueError(f"window must be in [0, 1], got {self.window}")
        if self.max_gradient is not None and self.max_gradient <= 0:
            raise ValueError(f"max_gradient must be positive or None, got {self.max_gradient}")
        if self.space not in get_args(GuidanceSpace):
            raise ValueError(f"space must be one of {get_args(GuidanceSpace)}, got {self.space!r}")
        if self.ascent_steps < 1:
            raise ValueError(f"ascent_steps must be >= 1, got {self.ascent_steps}")
        if self.ascent_steps > 1 and self.space != "clean":
            raise ValueError(
                f"ascent_steps = {self.ascent_steps} needs space 'clean' (the noisy guide is "
                f"one gradient scaled by Sigma_t), got space {self.space!r}; set ascent_steps "
                "to 1 for the noisy space"
            )
        if self.clearance_cap is not None and self.clearance_cap <= 0:
            raise ValueError(f"clearance_cap must be positive or None, got {self.clearance_cap}")
        for name in ("clearance_margin", "separation_margin", "place_margin"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    @property
    def idle(self) -> bool:
        """No term has a weight: the guide adds nothing."""
        weights = (self.scale, self.clearance_scale, self.separation_scale, self.place_scale)
        return not any(weights)


def clip_per_state(gradient: torch.Tensor, max_norm: float | None) -> torch.Tensor:
    """Scale each state's gradient [..., H, state] down to at most max_norm (MPD's clip)."""
    if max_norm is None:
        return gradient
    norm = gradient.norm(dim=-1, keepdim=True)
    return gradient * (max_norm / norm.clamp_min(max_norm))


class JointGuide:
    """guide(x_t, t) for `TrajectoryDiffusion.sample`: value and clearance gradients."""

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
        self.model, self.config, self.n_robots = model, config, n_robots
        self.critic, self.maze = critic, maze
        self.fixed = None if fixed is None else torch.as_tensor(fixed, dtype=torch.float32)
        self.places = None if places is None else torch.as_tensor(places, dtype=torch.float32)
        self.target = None if target is None else torch.as_tensor(target, dtype=torch.float32)
        self.offsets = None if offsets is None else torch.as_tensor(offsets, dtype=torch.float32)
        self.guided_below = round(config.window * model.config.n_steps)

    @property
    def space(self) -> str:
        """Read by the sampler: which sample the guide is given (x_t or the clean plan)."""
        return self.config.space

    def objective(self, x: torch.Tensor) -> torch.Tensor:
        """lambda V(X) - clearance_scale W(X) - separation_scale C(X) - place_scale P(X),
        summed over repeats, of x [R * N, H, state]."""
        positions = self.model.states(x)[..., :2]
        joint = positions.reshape(-1, self.n_robots, *positions.shape[1:])  # [R, N, H, 2]
        total = x.new_zeros(())
        if self.config.separation_scale > 0:
            cost = separation_cost(joint, self.config.separation_margin, self.fixed)
            total = total - self.config.separation_scale * cost.sum()
        if self.config.place_scale > 0:
            cost = place_cost(joint, self.places, self.config.place_margin)
            total = total - self.config.place_scale * cost.sum()
        if self.config.scale > 0:
            value = trajectory_value(self.critic, joint, self.target, self.offsets)
            total = total + self.config.scale * value.sum()
        if self.config.clearance_scale > 0:
            # Capped at 2 margins: noisy early states far outside the arena are not pushed
            # (an uncapped pull there made the sampler diverge).
            margin, cap = self.config.clearance_margin, self.config.clearance_cap
            shortfall = (margin - self.maze.sdf_torch(positions)).clamp(
                0.0, None if cap is None else cap * margin
            )
            total = total - self.config.clearance_scale * shortfall.square().sum()
        return total

    def __call__(self, x_t: torch.Tensor, t: int) -> torch.Tensor:
        """The guide term at step t of x_t, or of the predicted clean plan ("clean" space)."""
        if self.config.idle or t >= self.guided_below:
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
