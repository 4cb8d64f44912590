"""Joint plans for per-robot problems from the single-robot diffusion model.

Each robot's path is sampled with the wall-safe sampler's wall cost (`mrdiff.guidance.wall_safety`)
and a place term (off the other robots' starts and goals, where they stand still, so that the
paths can be timed in any order); the robots of a draw are sampled as one team with the
separation term (`separation_scale`), so that a robot that must pass another on a shared route
gets its own lane. Each path is smoothed where the walls leave room, so the car can drive its
turns (`path_smoothing`). A path that is not wall-safe is drawn again, up to the sampler's
attempts, and then gives way to the maze's shortest body route (`route_fallback`), as does a
path within `wall_margin` of the body's limit where the route keeps the margin. The
paths are then timed within the car's acceleration limits, longest path first, each robot
keeping apart from those timed before it (`retime_robots`, kind "accel"); with
`lane_choices`, a robot whose path finds no timing tries lanes beside it.
While the joint plan fails the success criterion, the robots at fault (left without
a timing, wall-unsafe, or over the limits) get fresh paths from fresh noise and are timed
against the robots already timed, which stay fixed; every round counts against the time
limit.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import torch
from scipy.spatial import cKDTree

from mrdiff.bounds import Count, Ge, Le, NonNegative, NonNegativeInt, Positive
from mrdiff.coordination.drivable import smooth_paths
from mrdiff.coordination.lanes import lane_alternatives
from mrdiff.coordination.retiming import RetimingConfig, points_along, retime_robots
from mrdiff.coordination.routes import route_path
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.evaluation.success import SuccessCriterion, joint_success, robot_checks
from mrdiff.evaluation.validity import plan_validity, swept_clearance
from mrdiff.guidance.clearance import ClearanceTerm
from mrdiff.guidance.conflict import ConflictTerm
from mrdiff.guidance.guide import Guide
from mrdiff.guidance.place import OthersPlacesTerm
from mrdiff.guidance.separation import SeparationTerm
from mrdiff.guidance.wall_safety import WallSafetyConfig
from mrdiff.maze import Maze

__all__ = [
    "JointPlan",
    "ModelPlannerConfig",
    "blockers",
    "plan_on_routes",
    "plan_with_model",
    "robots_at_fault",
    "sample_paths",
    "stretched",
    "with_routes",
]


@dataclass(frozen=True)
class JointPlan:
    """A planner's answer to one problem: positions [N, H, 2] (None when it found none), the
    seconds it took (every attempt), the rounds it used, the criterion's verdict and the
    robots that drive the maze's shortest route instead of a planned path."""

    positions: np.ndarray | None
    seconds: float
    rounds: int
    verdict: dict
    routed: tuple[int, ...] = ()


@dataclass(frozen=True)
class ModelPlannerConfig:
    """How `plan_with_model` plans."""

    wall_safety: WallSafetyConfig = field(default_factory=WallSafetyConfig)
    """The wall cost and attempts of each robot's path."""
    place_scale: NonNegative = 0.003
    """Weight of the term that keeps each path off the other robots' starts and goals (0:
    off)."""
    conflict_scale: NonNegative = 0.001
    """Weight of the conflict term on a replanned robot: off the timed plans of the robots
    kept, near the same time (`mrdiff.guidance.conflict`; 0: off)."""
    conflict_margin: Positive = 0.8
    """Distance the conflict term pushes below (m)."""
    conflict_window: NonNegativeInt = 5
    """Timesteps before and after the same t that the conflict term also keeps clear of."""
    separation_scale: NonNegative = 0.003
    """Weight of the separation term between the robots of one draw, which are then sampled
    as one team: their paths kept apart at the model's same time, so that where one robot
    must pass another the two paths take two lanes (0: each path sampled alone;
    docs/decisions.md says why 0.003)."""
    separation_margin: Positive = 0.8
    """Distance the separation term pushes below (m)."""
    path_smoothing: NonNegative = 1.0
    """Window (m of arc length) of the moving average each sampled path gets where it keeps
    `lane_clearance` from the walls, so the car can drive its turns
    (`mrdiff.coordination.drivable`; 0: off)."""
    lane_offset: NonNegative = 0.0
    """Shift of each sampled path to the right of its direction of travel, so that opposing
    streams pass on separate lanes (m; `mrdiff.coordination.lanes`; 0: off)."""
    lane_clearance: NonNegative = 0.33
    """Distance from every wall that the lane shift and the lane choices keep (m): the body
    and a margin."""
    lane_choices: tuple[Annotated[float, Ge(-2.0), Le(2.0)], ...] = (0.5, -0.5, 1.0, -1.0)
    """Lanes beside a robot's path that the timing tries, in order, when the path itself
    finds none: shifts to its right (m; negative: to its left), each kept only where it
    stays wall-safe (`mrdiff.coordination.lanes.in_lane`; empty: none; docs/decisions.md
    says why these)."""
    retiming: RetimingConfig = field(
        default_factory=lambda: RetimingConfig(kind="accel", restarts=2, longest_first=True)
    )
    """The timing of the paths (kind "accel": within the car's limits)."""
    sampling_steps: Count | None = 64
    """DDPM steps of each path, evenly spaced over the model's (respaced), or all of the
    model's when it has no more; None: all of them (why 64: docs/decisions.md, "Per-robot
    problems: the criterion, the timing, the planners")."""
    rounds: Count = 8
    """Rounds of fresh paths for the robots at fault, counting the first."""
    route_fallback: bool = True
    """A robot whose sampled path is still not wall-safe after the sampler's attempts drives
    the maze's shortest body route instead (`mrdiff.coordination.routes`): the model's draws
    for one trip hardly differ, so sampling it again gives the same wall (docs/decisions.md,
    "Routes where the model's path meets a wall")."""
    wall_margin: NonNegative = 0.05
    """Room for the car's tracking beyond the criterion's body radius (m): with
    `route_fallback`, a sampled path nearer a wall than radius + margin drives its route
    where the route keeps the margin (docs/decisions.md, "Paths the cars can drive")."""
    timing_horizon: Count | None = None
    """States of the joint plan: each sampled path is stretched evenly to this many before it
    is timed, so a timing may take longer than the model's horizon (waits included); None:
    the model's horizon."""
    criterion: SuccessCriterion = field(default_factory=SuccessCriterion)
    """What a joint plan must keep; its time limit stops the rounds."""

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise ValueError(f"rounds must be >= 1, got {self.rounds}")
        if self.timing_horizon is not None and self.timing_horizon < 2:
            raise ValueError(f"timing_horizon must be None or >= 2, got {self.timing_horizon}")
        if self.sampling_steps is not None and self.sampling_steps < 1:
            raise ValueError(f"sampling_steps must be None or >= 1, got {self.sampling_steps}")
        for name in (
            "place_scale",
            "conflict_scale",
            "separation_scale",
            "path_smoothing",
            "wall_margin",
            "lane_offset",
            "lane_clearance",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.conflict_margin <= 0 or self.conflict_window < 0:
            raise ValueError(
                f"need conflict_margin > 0 and conflict_window >= 0, got "
                f"{self.conflict_margin}, {self.conflict_window}"
            )
        if self.separation_margin <= 0:
            raise ValueError(f"separation_margin must be > 0, got {self.separation_margin}")
        if any(not -2.0 <= choice <= 2.0 for choice in self.lane_choices):
            raise ValueError(f"lane_choices must lie in [-2, 2] m, got {self.lane_choices}")


def blockers(
    path: np.ndarray, timed: np.ndarray, candidates: list[int], retiming: RetimingConfig
) -> list[int]:
    """The robots among candidates whose timed plan [H, 2] (rows of timed) alone leaves the
    path [H, 2] without a timing: the other side of its conflicts. A robot that never comes
    within the blocking distance of the path (with a step's length to spare) cannot block it
    and is not timed against. A path that finds no timing even with no other robot has no
    blockers: the path itself is at fault."""
    alone = dataclasses.replace(retiming, restarts=0)
    if retime_robots(path[None], alone)[1]:
        return []
    reach = retiming.separation + retiming.margin
    reach += np.linalg.norm(np.diff(path, axis=0), axis=-1).max(initial=0.0)
    tree = cKDTree(path)
    out = []
    for j in candidates:
        spare = reach + np.linalg.norm(np.diff(timed[j], axis=0), axis=-1).max(initial=0.0)
        if tree.query(timed[j], distance_upper_bound=spare)[0].min() == np.inf:
            continue
        if retime_robots(path[None], alone, fixed=timed[j : j + 1])[1]:
            out.append(j)
    return out


def robots_at_fault(
    positions: np.ndarray, maze: Maze, criterion: SuccessCriterion, unresolved: list[int]
) -> list[int]:
    """Robots whose path must change: left without a timing, wall-unsafe, or over the
    car's limits."""
    robots = robot_checks(positions, maze, criterion)
    fails = ~(robots["wall_safe"] & robots["within_limits"])
    return sorted(set(unresolved) | set(np.flatnonzero(fails).tolist()))


def _others_places(starts: np.ndarray, goals: np.ndarray, robots: np.ndarray) -> np.ndarray:
    """[len(robots), 2 (N - 1), 2]: every other robot's start and goal, for each robot."""
    places = np.stack([starts, goals], axis=1)  # [N, 2, 2]
    return np.stack([np.delete(places, r, axis=0).reshape(-1, 2) for r in robots]).astype(
        np.float32
    )


def sample_paths(
    model: TrajectoryDiffusion,
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    config: ModelPlannerConfig,
    *,
    seed: int,
    robots: list[int] | None = None,
    fixed: np.ndarray | None = None,
) -> np.ndarray:
    """Paths [len(robots), H, 2] of the given robots (default: all), each off the walls and
    off every other robot's start and goal (and, given fixed [K, H, 2], off those plans near
    the same time; with `separation_scale`, off each other at the same time), a plan that is
    not wall-safe drawn again up to `wall_safety.attempts` samples."""
    robots = np.arange(len(starts)) if robots is None else np.asarray(robots, dtype=int)
    guidance = config.wall_safety.guidance()
    steps = config.sampling_steps
    if steps is not None and steps >= model.config.n_steps:
        steps = None
    paths = np.empty((len(robots), model.horizon, 2))
    pending = np.arange(len(robots))
    for number in range(config.wall_safety.attempts):
        chosen = robots[pending]
        terms = [(guidance.clearance_scale, ClearanceTerm(
            maze, guidance.clearance_margin, guidance.clearance_cap
        ))]  # fmt: skip
        if len(starts) > 1:
            others = torch.as_tensor(_others_places(starts, goals, chosen))
            terms.append((config.place_scale, OthersPlacesTerm(others, guidance.place_margin)))
        if fixed is not None and len(fixed):
            tiled = torch.as_tensor(np.broadcast_to(fixed, (len(chosen), *fixed.shape)).copy())
            conflict = ConflictTerm(tiled, config.conflict_margin, config.conflict_window)
            terms.append((config.conflict_scale, conflict))
        together = config.separation_scale > 0 and len(chosen) > 1
        if together:
            terms.append((config.separation_scale, SeparationTerm(config.separation_margin)))
        draw = int(np.random.SeedSequence([seed, number]).generate_state(1)[0])
        fresh = model.sample(
            torch.as_tensor(starts[chosen], dtype=torch.float32),
            torch.as_tensor(goals[chosen], dtype=torch.float32),
            seed=draw,
            guide=Guide(model, guidance, terms, n_robots=len(chosen) if together else 1),
            steps=steps,
        ).numpy()[..., :2]
        fresh = smooth_paths(fresh, maze, config.path_smoothing, clearance=config.lane_clearance)
        safe = plan_validity(fresh, starts[chosen], goals[chosen], maze)["wall_safe"]
        if config.lane_offset > 0:
            fresh, safe = _in_lanes(fresh, safe, maze, config)
        paths[pending] = fresh
        pending = pending[~safe]
        if not len(pending):
            break
    return paths


def _in_lanes(paths, safe, maze, config):
    """The paths shifted into their lanes where the shifted path is wall-safe too; the
    others as sampled."""
    lanes = lane_alternatives(paths, maze, (config.lane_offset,), clearance=config.lane_clearance)
    kept = np.array([len(lane) > 0 for lane in lanes], dtype=bool)
    shifted = [lane[0] if len(lane) else path for lane, path in zip(lanes, paths, strict=True)]
    return np.array(shifted).reshape(paths.shape), safe | kept


def _lanes(paths, maze, config) -> list[np.ndarray] | None:
    """The lane choices of each path, or None when the config has none."""
    if not config.lane_choices:
        return None
    return lane_alternatives(paths, maze, config.lane_choices, clearance=config.lane_clearance)


def with_routes(
    paths: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    config: ModelPlannerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The paths [R, H, 2] of robots from starts to goals [R, 2], where the config asks for
    it each replaced by its shortest body route (`route_path`): a path that is not wall-safe
    by a route that is, one that is wall-safe but nearer the walls than the radius plus
    `wall_margin` by a route that keeps the margin; and [R] whether each drives its route."""
    paths = np.array(paths, dtype=float)
    routed = np.zeros(len(paths), dtype=bool)
    if not config.route_fallback or not len(paths):
        return paths, routed
    radius = config.criterion.radius  # the criterion's wall check
    roomy = radius + config.wall_margin
    clearance = swept_clearance(maze, paths)
    for i in np.flatnonzero(clearance < roomy):
        route = route_path(maze, starts[i], goals[i], paths.shape[1], radius=roomy)
        if route is None and clearance[i] < radius:
            route = route_path(maze, starts[i], goals[i], paths.shape[1], radius=radius)
        if route is not None:
            paths[i], routed[i] = route, True
    return paths, routed


def stretched(paths: np.ndarray, horizon: int) -> np.ndarray:
    """Paths [N, H, 2] resampled evenly in time to [N, horizon, 2] (the same when H is
    horizon): state k lies at k (H - 1) / (horizon - 1) of the original steps."""
    paths = np.asarray(paths, dtype=float)
    if paths.shape[1] == horizon:
        return paths
    steps = np.arange(paths.shape[1], dtype=float)  # the state index as the path's parameter
    times = np.linspace(0, paths.shape[1] - 1, horizon)
    out = np.array([points_along(path, steps, times) for path in paths])
    return out.reshape(len(paths), horizon, 2)  # also for no paths


def plan_with_model(
    model: TrajectoryDiffusion,
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    config: ModelPlannerConfig = ModelPlannerConfig(),
    *,
    seed: int = 0,
) -> JointPlan:
    """A joint plan [N, H, 2] for robots from starts to goals [N, 2]."""
    begin = time.perf_counter()
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    limit = config.criterion.time_limit
    horizon = config.timing_horizon or model.horizon
    paths, routed = with_routes(
        sample_paths(model, starts, goals, maze, config, seed=seed), starts, goals, maze, config
    )
    paths = stretched(paths, horizon)
    timed, unresolved = retime_robots(
        paths, config.retiming, alternatives=_lanes(paths, maze, config)
    )
    rounds = 1
    while rounds < config.rounds and time.perf_counter() - begin < limit:
        fault = robots_at_fault(timed, maze, config.criterion, unresolved)
        if not fault:
            break
        # As conflict-based search branches on both robots of a conflict: the robots whose
        # plans block an unresolved one are replanned with it.
        others = [r for r in range(len(timed)) if r not in fault]
        for robot in unresolved:
            fault = sorted(set(fault) | set(blockers(paths[robot], timed, others, config.retiming)))
        keep = [r for r in range(len(timed)) if r not in fault]
        round_seed = int(np.random.SeedSequence([seed, rounds]).generate_state(1)[0])
        kept = stretched(timed[keep], model.horizon)  # the conflict term's time is the model's
        fresh = sample_paths(
            model, starts, goals, maze, config, seed=round_seed, robots=fault, fixed=kept
        )
        fresh, routed[fault] = with_routes(fresh, starts[fault], goals[fault], maze, config)
        paths[fault] = stretched(fresh, horizon)
        lanes = _lanes(paths[fault], maze, config)
        again, left = retime_robots(
            paths[fault], config.retiming, fixed=timed[keep], alternatives=lanes
        )
        timed[fault] = again
        unresolved = [fault[i] for i in left]
        rounds += 1
    seconds = time.perf_counter() - begin
    verdict = joint_success(timed, goals, maze, seconds=seconds, criterion=config.criterion)
    return JointPlan(
        positions=timed,
        seconds=seconds,
        rounds=rounds,
        verdict=verdict,
        routed=tuple(int(r) for r in np.flatnonzero(routed)),
    )


def plan_on_routes(
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    horizon: int,
    config: ModelPlannerConfig = ModelPlannerConfig(),
) -> JointPlan:
    """The model planner without the model, the simplest alternative to it: every robot on
    its shortest body route (`route_path`), timed within the car's limits with the same
    lanes and order as the model planner's paths (one timing: the routes do not change from
    round to round). A robot with no route drives the straight line, which the criterion
    then fails by a wall."""
    begin = time.perf_counter()
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    paths = np.empty((len(starts), horizon, 2))
    routed = []
    for i, (start, goal) in enumerate(zip(starts, goals, strict=True)):
        route = route_path(maze, start, goal, horizon)
        if route is None:
            paths[i] = np.linspace(start, goal, horizon)
        else:
            paths[i] = route
            routed.append(i)
    timed, _ = retime_robots(paths, config.retiming, alternatives=_lanes(paths, maze, config))
    seconds = time.perf_counter() - begin
    verdict = joint_success(timed, goals, maze, seconds=seconds, criterion=config.criterion)
    return JointPlan(
        positions=timed,
        seconds=seconds,
        rounds=1,
        verdict=verdict,
        routed=tuple(routed),
    )
