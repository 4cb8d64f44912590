"""Re-timing robots along their own planned paths, in priority order, so they keep apart.

Path-velocity decomposition (Kant and Zucker, 1986): each robot keeps the path of its plan,
and only *when* it is where along that path changes. Robots are taken in priority order;
each later one gets a timing that keeps it `separation` from every earlier one, which stays
fixed. Two timings:
- `delay`: a start delay, then the path at constant speed to arrive at t = H-1, the
  smallest delay that keeps apart (the simplest re-timing; a later robot is faster, so it
  can run into an earlier one from behind on a shared corridor);
- `profile`: any speed profile along the path, found by dynamic programming over
  (t, arc length) that minimises the summed squared distance to where the plan's own
  timing puts the robot (so a robot nothing blocks keeps the model's timing), with steps
  of at most `max_step` and arrival at t = H-1;
- `accel`: the same search with the car's acceleration bounded too: a step changes by at most
  `limits`' braking (the lesser of its braking and acceleration from rest) per period, from
  rest at the start and, with `stop_at_goal`, to rest at the goal; speeds are capped by the
  top speed and by the lateral limit over the path's turns
  (`mrdiff.coordination.accel_timing`).
The priority order is shortest path first (the robot nearest its goal leads); a robot for
which no timing keeps apart moves to the front and the order restarts, up to `restarts`
times; if none succeeds, the attempt with the fewest robots left unresolved is returned, and
those robots keep their planned timing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal, get_args

import numpy as np
from scipy.ndimage import minimum_filter1d
from scipy.spatial import cKDTree

from mrdiff.bounds import Gt, Le, NonNegative, NonNegativeInt, Positive
from mrdiff.coordination.accel_timing import accel_timing_index, turn_speed_cap
from mrdiff.evaluation.metrics import step_distances
from mrdiff.sim.car import SimConfig
from mrdiff.sim.limits import CarLimits

__all__ = [
    "RetimingConfig",
    "RetimingKind",
    "retime",
    "retime_robots",
    "path_order",
    "arc_lengths",
    "points_along",
    "delay_timing",
    "profile_timing",
    "near_steps",
    "cheapest_timing",
]

RetimingKind = Literal["delay", "profile", "accel"]
SMOOTHING_PASSES = 16
GRID_STEPS = 8


@dataclass(frozen=True)
class RetimingConfig:
    """How robots are re-timed along their paths."""

    kind: RetimingKind = "profile"
    """"delay": a start delay then constant speed; "profile": any speed profile (DP) with
    bounded steps; "accel": any speed profile within the car's acceleration limits."""
    separation: Positive = 0.7
    """Distance every pair keeps, at the states and along the steps (m): rho_agent (0.508)
    plus room for the cars' tracking error (docs/decisions.md, "Collision-free joint plans")."""
    margin: NonNegative = 0.05
    """Extra distance the search keeps from the earlier robots' states and steps (m), so
    that the exact step-wise check, with both robots moving, passes."""
    max_step: Positive = 0.42
    """Largest step (m): the car's top speed times the control period."""
    max_speedup: Positive = 2.0
    """Steps are also at most this many times the plan's mean step, so that catching up
    after a wait stays within the plan-quality bound (no step over 3x the median)."""
    resolution: Positive = 0.05
    """Arc-length grid of the speed-profile search (m); finer for short paths, so that the
    largest step spans at least GRID_STEPS points."""
    restarts: NonNegativeInt = 12
    """Times a robot that finds no timing is moved to the front and the order restarts."""
    limits: CarLimits = field(default_factory=CarLimits)
    """The car's limits that the accel kind keeps to."""
    control_period: Positive = SimConfig().control_period
    """Seconds between two states (the accel kind's acceleration is per period)."""
    longest_first: bool = False
    """Time the robots longest path first (least slack first) instead of shortest first."""
    limit_share: Annotated[float, Gt(0), Le(1)] = 0.9
    """Share of the car's acceleration and lateral limits the accel kind plans to: a chord
    across a bend is shorter than the arc it spans, and the car tracks with some error."""
    stop_at_goal: bool = True
    """The accel kind arrives at rest (the last step no longer than one speed quantum)."""

    @property
    def planned_accel(self) -> float:
        """The acceleration (m/s^2) the accel kind plans to: limit_share of the lesser of the
        car's braking and acceleration from rest."""
        return self.limit_share * min(self.limits.braking, self.limits.accel_from_rest)

    @property
    def planned_lateral(self) -> float:
        """The lateral acceleration (m/s^2) the accel kind plans to."""
        return self.limit_share * self.limits.lateral

    def __post_init__(self) -> None:
        if self.kind not in get_args(RetimingKind):
            raise ValueError(
                f"retiming kind must be one of {get_args(RetimingKind)}, got {self.kind!r}"
            )
        for name in (
            "separation",
            "max_step",
            "max_speedup",
            "resolution",
            "control_period",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"retiming {name} must be positive, got {getattr(self, name)}")
        if not 0 < self.limit_share <= 1:
            raise ValueError(f"retiming limit_share must be in (0, 1], got {self.limit_share}")
        if self.margin < 0 or self.restarts < 0:
            raise ValueError(
                f"retiming margin and restarts must be >= 0, got {self.margin}, {self.restarts}"
            )
        if self.resolution > self.max_step:
            raise ValueError(
                f"retiming resolution {self.resolution} m must not exceed max_step "
                f"{self.max_step} m"
            )


def path_order(positions: np.ndarray) -> np.ndarray:
    """Priority order: shortest path first (ties by robot index)."""
    lengths = np.linalg.norm(np.diff(positions, axis=1), axis=-1).sum(axis=1)
    return np.argsort(lengths, kind="stable")


def arc_lengths(path: np.ndarray) -> np.ndarray:
    """[H]: the arc length of each point of the polyline path [H, 2] from its first."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=-1))])


def points_along(path: np.ndarray, arc: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths s [...] along the polyline path [H, 2]."""
    return np.stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])], axis=-1)


def _apart(candidates: np.ndarray, fixed: np.ndarray, separation: float) -> np.ndarray:
    """[...]: each candidate plan [..., H, 2] keeps `separation` from every fixed plan
    [K, H, 2], at the states and along the steps."""
    if len(fixed) == 0:
        return np.ones(candidates.shape[:-2], dtype=bool)
    closest = step_distances(fixed - candidates[..., None, :, :])  # [..., K, H - 1]
    return closest.min(axis=(-2, -1)) >= separation


def delay_timing(path: np.ndarray, fixed: np.ndarray, config: RetimingConfig) -> np.ndarray | None:
    """The path [H, 2] driven evenly after the smallest wait at its start that keeps it
    `config.separation` from every fixed plan [K, H, 2] at every step; None if none does."""
    horizon, arc = len(path), arc_lengths(path)
    length = arc[-1]
    latest = horizon - 1 - int(np.ceil(length / config.max_step))
    t, begin, size = np.arange(horizon), 0, 1
    # The delays smallest first, in chunks that double: all of a chunk's candidates are
    # checked at once, and at most half of the work is spent past the first that keeps apart.
    while begin <= latest:
        delay = np.arange(begin, min(begin + size, latest + 1))[:, None]
        fraction = np.clip((t[None] - delay) / (horizon - 1 - delay), 0.0, 1.0)
        candidates = points_along(path, arc, fraction * length)  # [D, H, 2]
        apart = np.flatnonzero(_apart(candidates, fixed, config.separation))
        if len(apart):
            return candidates[apart[0]]
        begin, size = begin + size, 2 * size
    return None


def near_steps(points: np.ndarray, fixed: np.ndarray, radius: float) -> np.ndarray:
    """[H - 1, M]: grid point m [M, 2] is within `radius` of some fixed robot's step
    t -> t + 1 (fixed [K, H, 2]). Two k-d trees find the pairs of a grid point and a step
    whose midpoint lies within radius + the longest half step (a point within `radius` of a
    step is that near its midpoint); a pair whose midpoint is within `radius` is near, and
    only the others are measured exactly (point to segment)."""
    a, b = fixed[:, :-1].reshape(-1, 2), fixed[:, 1:].reshape(-1, 2)  # [K * (H - 1), 2]
    reach = radius + np.linalg.norm(b - a, axis=-1).max() / 2
    pairs = cKDTree((a + b) / 2).sparse_distance_matrix(
        cKDTree(points), reach, output_type="ndarray"
    )
    near = np.zeros((fixed.shape[1] - 1, len(points)), dtype=bool)
    if not len(pairs):
        return near
    step, point = pairs["i"].astype(int), pairs["j"].astype(int)
    hit = pairs["v"] < radius
    shell = np.flatnonzero(~hit)
    ab, ap = (b - a)[step[shell]], points[point[shell]] - a[step[shell]]
    squared = (ab**2).sum(-1)
    along = np.clip((ap * ab).sum(-1) / np.where(squared > 0, squared, 1.0), 0.0, 1.0)
    hit[shell] = ((ap - along[:, None] * ab) ** 2).sum(-1) < radius**2
    near[step[hit] % (fixed.shape[1] - 1), point[hit]] = True
    return near


def profile_timing(
    path: np.ndarray, fixed: np.ndarray, config: RetimingConfig
) -> np.ndarray | None:
    """The path [H, 2] with the speed profile of `cheapest_timing` over a grid along it,
    kept off the fixed plans [K, H, 2] and within max_step a step, smoothed where the
    step-wise check allows; None if no timing keeps apart."""
    horizon, arc = len(path), arc_lengths(path)
    length = arc[-1]
    largest = min(config.max_step, config.max_speedup * length / (horizon - 1))
    resolution = min(config.resolution, largest / GRID_STEPS)
    grid = np.append(np.arange(0.0, length, resolution), length)
    points = points_along(path, arc, grid)  # [M, 2]
    blocked = np.zeros((horizon, len(grid)), dtype=bool)
    if len(fixed):
        near = near_steps(points, fixed, config.separation + config.margin)
        blocked[:-1] |= near
        blocked[1:] |= near
    width = max(1, int(largest / resolution + 1e-9))
    index = cheapest_timing(grid, arc, blocked, width)
    if index is None:
        return None
    # The grid makes steps alternate between multiples of the resolution; smoothing the arc
    # length over time evens them (it stays monotone and within max_step), as long as the
    # exact step-wise check still passes.
    for passes in (SMOOTHING_PASSES, SMOOTHING_PASSES // 4, 0):
        candidate = points_along(path, arc, _smoothed(grid[index], passes))
        if _apart(candidate, fixed, config.separation):
            return candidate
    return None


def _accel_timing(path: np.ndarray, fixed: np.ndarray, config: RetimingConfig) -> np.ndarray | None:
    arc = arc_lengths(path)
    length, dt = arc[-1], config.control_period
    quantum = config.planned_accel * dt**2
    points = max(1, int(np.ceil(length / quantum)))
    quantum = length / points if length > 0 else quantum
    grid = np.arange(points + 1) * quantum
    top = int(np.floor(config.limits.top_speed * dt / quantum + 1e-9))
    cap = turn_speed_cap(path, arc, grid, quantum, top, config.planned_lateral * dt**2)
    lag = (grid[None] - arc[:, None]) ** 2  # [H, M + 1]
    if len(fixed):
        near = near_steps(points_along(path, arc, grid), fixed, config.separation + config.margin)
        lag[:-1][near] = np.inf
        lag[1:][near] = np.inf
    if length == 0:
        return path.copy() if np.isfinite(lag[:, 0]).all() else None
    index = accel_timing_index(lag, cap, stop_at_goal=config.stop_at_goal)
    if index is None:
        return None
    candidate = points_along(path, arc, grid[index])
    return candidate if _apart(candidate, fixed, config.separation) else None


def cheapest_timing(
    grid: np.ndarray, arc: np.ndarray, blocked: np.ndarray, width: int
) -> np.ndarray | None:
    """Grid index [H] of each t on the cheapest timing: from grid point 0 at t = 0 to the
    last at t = H-1, each step forward by 0 to `width` grid points, no blocked [H, M] point;
    the cost of being at m at t is the squared lag behind (or lead on) the plan's own timing
    arc [H], so that a robot nothing blocks keeps the model's timing. None: no timing."""
    horizon, size = blocked.shape
    costs = np.empty((horizon, size))
    costs[0] = np.inf
    costs[0, 0] = 0.0 if not blocked[0, 0] else np.inf
    lag = (grid[None] - arc[:, None]) ** 2  # [H, M]
    lag[blocked] = np.inf  # a blocked point costs infinitely much
    for t in range(1, horizon):
        # The cheapest arrival at m: the least cost over m - width .. m at t - 1.
        minimum_filter1d(
            costs[t - 1], width + 1, output=costs[t], mode="constant", cval=np.inf,
            origin=width // 2,
        )  # fmt: skip
        costs[t] += lag[t]
    if not np.isfinite(costs[-1, -1]):
        return None
    # Back from the goal: each t's predecessor is the first (the longest step) of the cheapest.
    index = np.empty(horizon, dtype=int)
    index[-1] = size - 1
    for t in range(horizon - 1, 0, -1):
        low = max(0, index[t] - width)
        index[t - 1] = low + int(np.argmin(costs[t - 1, low : index[t] + 1]))
    return index


def _smoothed(s: np.ndarray, passes: int) -> np.ndarray:
    """s [H] after `passes` of (s_t-1 + 2 s_t + s_t+1) / 4 inside, the ends fixed."""
    s = s.copy()
    for _ in range(passes):
        s[1:-1] = (s[:-2] + 2 * s[1:-1] + s[2:]) / 4
    return s


def retime(
    positions: np.ndarray, config: RetimingConfig = RetimingConfig()
) -> tuple[np.ndarray, int]:
    """A joint plan [N, H, 2] re-timed along its paths, and the number of robots for which
    no timing kept apart (0: every pair keeps `config.separation`)."""
    out, failed = retime_robots(positions, config)
    return out, len(failed)


def retime_robots(
    positions: np.ndarray,
    config: RetimingConfig = RetimingConfig(),
    fixed: np.ndarray | None = None,
    alternatives: list[np.ndarray] | None = None,
) -> tuple[np.ndarray, list[int]]:
    """`retime`, naming the robots left unresolved (they keep their planned timing). fixed
    [K, H, 2]: robots already timed that every robot here keeps apart from as well.
    alternatives: for each robot, other paths [A, H, 2] tried in order when its own finds no
    timing (a lane beside it, say); a robot timed on one of them drives that path."""
    positions = np.asarray(positions, dtype=float)
    fixed = np.empty((0, *positions.shape[1:])) if fixed is None else np.asarray(fixed, float)
    if alternatives is not None and len(alternatives) != len(positions):
        raise ValueError(
            f"alternatives must hold one array per robot ({len(positions)}), got "
            f"{len(alternatives)}"
        )
    single = {"delay": delay_timing, "profile": profile_timing, "accel": _accel_timing}[config.kind]

    def timing(robot: int, others: np.ndarray) -> np.ndarray | None:
        for path in [positions[robot], *([] if alternatives is None else alternatives[robot])]:
            timed = single(path, others, config)
            if timed is not None:
                return timed
        return None

    order = list(path_order(positions))
    if config.longest_first:
        order = order[::-1]
    best, best_failed = positions, list(range(len(positions) + 1))
    for _ in range(config.restarts + 1):
        out, failed = positions.copy(), []
        for rank, robot in enumerate(order):
            done = [r for r in order[:rank] if r not in failed]
            timed = timing(robot, np.concatenate([fixed, out[done]]))
            if timed is None:
                failed.append(robot)
            else:
                out[robot] = timed
        if len(failed) < len(best_failed):
            best, best_failed = out, failed
        if not failed:
            break
        order = [failed[0]] + [r for r in order if r != failed[0]]
    return best, sorted(int(r) for r in best_failed)
