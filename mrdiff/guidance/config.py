"""GuidanceConfig: how the reverse process is steered (the space, the window, the ascent, the
clip) and the weights and margins of the terms a guide may hold."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from mrdiff.bounds import Count, NonNegative, Positive, Share

__all__ = ["GuidanceConfig", "GuidanceSpace"]

GuidanceSpace = Literal["noisy", "clean"]


@dataclass(frozen=True)
class GuidanceConfig:
    """How the reverse process is steered; chosen on the validation scenarios `ring`,
    `convoy`, `convoy8` and `convoy16`, never on a test scenario (docs/decisions.md, "The
    guided drop" and "More robots: the set critic")."""

    scale: NonNegative = 0.005
    """lambda: weight of grad V in the guide term (chosen by `make sweep` on `ring`,
    `convoy`, `convoy8` and `convoy16` for the set critic, in the clean space; the noisy space
    needs ~1e3-1e4x more, as Sigma_t scales it)."""
    window: Share = 0.25
    """Share of the reverse steps that are guided, the last (least noisy) ones, as MPD does:
    step t is guided when t < window * T (1: every step). In the clean space shifts before
    the last quarter are denoised away, so 0.25 guides for a quarter of the cost
    (docs/decisions.md, "The guided drop")."""
    max_gradient: Positive | None = None
    """Clip each state's guide term to this norm (normalised units); None: off."""
    space: GuidanceSpace = "clean"
    """Where the guide acts. "noisy": Algorithm 1, grad V(X_t) of the noisy sample added to
    the mean as lambda Sigma_t grad V. "clean": V of the predicted clean plan tau_0(X_t),
    whose lambda grad V shifts tau_0 before the posterior mean: the critic sees plans like
    those it trained on, and the late steps, where Sigma_t is ~1e-4, still move the plan
    (docs/decisions.md, "The guided drop")."""
    ascent_steps: Count = 4
    """"clean" space only: the shift of tau_0 is this many gradient steps of lambda / steps
    each, every one taken where the last one ended, so the wall term sees the plan the value
    term pushed (one step overshoots into walls it cannot see; docs/decisions.md)."""
    clearance_scale: NonNegative = 0.0
    """Weight of the wall-clearance term (0: none)."""
    clearance_margin: Positive = 0.5
    """States closer than this to a wall (m) are pushed away."""
    clearance_cap: Positive | None = 2.0
    """The wall term's shortfall is capped at this many margins, so that states deep in a
    wall or far outside the arena are not pulled (uncapped and unclipped, the pull can make
    the sampler diverge); None: uncapped, for use with `max_gradient`."""
    separation_scale: NonNegative = 0.0
    """Weight of the analytic separation cost between robots (`mrdiff.guidance.
    separation`; 0: none). No critic: the ablation of the learned value."""
    separation_margin: Positive = 0.7
    """Pairs of states closer than this (m) are pushed apart (rho_agent is 0.508 m)."""
    place_scale: NonNegative = 0.0
    """Weight of the cost of passing near the other robots' starts and goals, where they
    stand still (`mrdiff.guidance.place`; 0: none)."""
    place_margin: Positive = 0.8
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
