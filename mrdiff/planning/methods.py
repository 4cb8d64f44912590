"""The planning methods and their settings. Methods (`METHOD_SPECS`):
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
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, get_args

from mrdiff.bounds import Count, NonNegative, NonNegativeInt
from mrdiff.coordination.retiming import RetimingConfig, RetimingKind
from mrdiff.evaluation.success import SuccessCriterion
from mrdiff.guidance import GuidanceConfig

__all__ = [
    "BEST_METHOD",
    "METHODS",
    "METHOD_SPECS",
    "Method",
    "MethodSpec",
    "PlanningConfig",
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


@dataclass(frozen=True)
class MethodSpec:
    """How a method plans: its sampler, the terms of its guide, and its re-timing."""

    sampler: Literal["joint", "prioritized"] = "joint"
    """"joint": every robot in one batch; "prioritized": one robot after another."""
    value: bool = False
    """The MAPPO value term (weight guidance.scale)."""
    clearance: bool = False
    """The wall-clearance term (weight guidance.clearance_scale; separation_clearance_scale
    in a method with the separation term)."""
    separation: bool = False
    """The analytic separation term (weight guidance.separation_scale)."""
    places: bool = False
    """The term that keeps each robot off the others' starts and goals (weight
    guidance.place_scale)."""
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
    """Planners to run, each by its name (`mrdiff.planning.methods.METHODS`)."""
    repeats: Count = 10
    """Paired joint plans per method (the paper's 10) that the interference rates and their
    paired intervals are taken over: the first `repeats` of the plans."""
    success_repeats: Count = 50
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
    guidance: GuidanceConfig = field(
        default_factory=lambda: GuidanceConfig(
            clearance_scale=0.001, separation_scale=0.001, place_scale=0.003
        )
    )
    """The guides' settings and the weight of each term: `scale` the value's,
    `clearance_scale` the wall's, `separation_scale` the separation cost's, `place_scale` the
    others' starts and goals'; a method's guide has the terms it names (`METHOD_SPECS`) at
    these weights, the others at 0 (weights chosen on the validation scenarios,
    docs/decisions.md, "The guided drop" and "Collision-free joint plans")."""
    separation_clearance_scale: NonNegative = 0.003
    """Weight of the wall term in the methods with the separation cost, in place of
    guidance.clearance_scale: pushed apart, robots reach walls the value guide leaves alone
    (docs/decisions.md, "Collision-free joint plans")."""
    attempts: Count = 3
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
    sampling_steps: Count | None = None
    """DDPM steps a plan takes, evenly spaced over the model's n_steps with the schedule
    respaced to them (`TrajectoryDiffusion.sampling_times`); None: all n_steps (the paper's
    256). Fewer steps plan proportionally faster, and the guides act on fewer steps: the
    paper profile keeps all (docs/results.md, "Fewer sampling steps")."""
    seed: NonNegativeInt = 0
    """Seed of the shared initial and step noise."""
    torch_threads: Count = 2
    """Threads for torch while planning."""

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
        if self.separation_clearance_scale < 0:
            raise ValueError(
                f"separation_clearance_scale must be >= 0, got {self.separation_clearance_scale}"
            )
        # A method that names a term needs that term's weight (the value's may be 0: the
        # lambda sweep's baseline is guided at lambda = 0).
        unweighted: dict[tuple[str, str], list[str]] = {}
        for method in self.methods:
            spec = METHOD_SPECS[method]
            for term, (name, weight) in self._term_weights(method).items():
                if term != "value" and getattr(spec, term) and weight == 0:
                    unweighted.setdefault((term, name), []).append(method)
        if unweighted:
            (term, name), methods = next(iter(unweighted.items()))
            raise ValueError(
                f"methods {methods} use the {term} term, but {name} is 0: set it positive or "
                "leave those methods out"
            )

    def _term_weights(self, method: str) -> dict[str, tuple[str, float]]:
        """Each guide term of METHOD_SPECS: the field that holds its weight in the method's
        guide, and that weight (the wall's is separation_clearance_scale in a method with the
        separation term)."""
        guidance = self.guidance
        wall = ("guidance.clearance_scale", guidance.clearance_scale)
        if METHOD_SPECS[method].separation:
            wall = ("separation_clearance_scale", self.separation_clearance_scale)
        return {
            "value": ("guidance.scale", guidance.scale),
            "clearance": wall,
            "separation": ("guidance.separation_scale", guidance.separation_scale),
            "places": ("guidance.place_scale", guidance.place_scale),
        }

    def plans_of(self, method: str) -> int:
        """How many joint plans the method plans."""
        return self.success_repeats if method in self.success_methods else self.repeats

    def guide_config(self, method: str) -> GuidanceConfig | None:
        """The method's guide, None when it has none: the terms it names at their weights,
        the others at 0."""
        spec = METHOD_SPECS[method]
        weights = {
            term: weight if getattr(spec, term) else 0.0
            for term, (_, weight) in self._term_weights(method).items()
        }
        config = dataclasses.replace(
            self.guidance,
            scale=weights["value"],
            clearance_scale=weights["clearance"],
            separation_scale=weights["separation"],
            place_scale=weights["places"],
        )
        return None if config.idle else config
