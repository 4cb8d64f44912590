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
  of at most `max_step` and arrival at t = H-1.
The priority order is shortest path first (the robot nearest its goal leads); a robot for
which no timing keeps apart moves to the front and the order restarts, up to `restarts`
times; if none succeeds, the attempt with the fewest robots left unresolved is returned, and
those robots keep their planned timing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.spatial import cKDTree

from mrdiff.coordination.collisions import step_distances

__all__ = ["RetimingConfig", "RetimingKind", "retime", "path_order"]

RetimingKind = Literal["delay", "profile"]
SMOOTHING_PASSES = 16
GRID_STEPS = 8


@dataclass(frozen=True)
class RetimingConfig:
    """How robots are re-timed along their paths."""

    kind: RetimingKind = "profile"
    """"delay": a start delay then constant speed; "profile": any speed profile (DP)."""
    separation: float = 0.7
    """Distance every pair keeps, at the states and along the steps (m): rho_agent (0.508)
    plus room for the cars' tracking error; at 0.508 the re-timed plans of `convoy16` left
    0.44 % car-car contact when driven, at 0.7 0.16 % (docs/decisions.md)."""
    margin: float = 0.05
    """Extra distance the search keeps from the earlier robots' states and steps (m), so
    that the exact step-wise check, with both robots moving, passes."""
    max_step: float = 0.42
    """Largest step (m): the car's top speed times the control period."""
    max_speedup: float = 2.0
    """Steps are also at most this many times the plan's mean step, so that catching up
    after a wait stays within the plan-quality bound (no step over 3x the median)."""
    resolution: float = 0.05
    """Arc-length grid of the speed-profile search (m); finer for short paths, so that the
    largest step spans at least GRID_STEPS points."""
    restarts: int = 12
    """Times a robot that finds no timing is moved to the front and the order restarts."""

    def __post_init__(self) -> None:
        if self.kind not in get_args(RetimingKind):
            raise ValueError(
                f"retiming kind must be one of {get_args(RetimingKind)}, got {self.kind!r}"
            )
        for name in ("separation", "max_step", "max_speedup", "resolution"):
            if getattr(self, name) <= 0:
                raise ValueError(f"retiming {name} must be positive, got {getattr(self, name)}")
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


def _arc(path: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=-1))])


def _along(path: np.ndarray, arc: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths s [...] along the polyline path [H, 2]."""
    return np.stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])], axis=-1)


def _apart(candidate: np.ndarray, fixed: np.ndarray, separation: float) -> bool:
    """True when the plan [H, 2] keeps `separation` from each fixed plan [K, H, 2]."""
    return len(fixed) == 0 or bool(step_distances(fixed - candidate).min() >= separation)


def _delay_timing(path: np.ndarray, fixed: np.ndarray, config: RetimingConfig) -> np.ndarray | None:
    horizon, arc = len(path), _arc(path)
    length = arc[-1]
    latest = horizon - 1 - int(np.ceil(length / config.max_step))
    for delay in range(max(latest, -1) + 1):
        fraction = np.clip((np.arange(horizon) - delay) / (horizon - 1 - delay), 0.0, 1.0)
        candidate = _along(path, arc, fraction * length)
        if _apart(candidate, fixed, config.separation):
            return candidate
    return None


def _near_steps(points: np.ndarray, fixed: np.ndarray, radius: float) -> np.ndarray:
    """[H - 1, M]: grid point m [M, 2] is within `radius` of some fixed robot's step
    t -> t + 1 (fixed [K, H, 2]). Only the pairs of a grid point and a step whose midpoint
    two k-d trees find within radius + the longest half step are measured exactly (point to
    segment): a point within `radius` of a step is that near its midpoint."""
    a, b = fixed[:, :-1].reshape(-1, 2), fixed[:, 1:].reshape(-1, 2)  # [K * (H - 1), 2]
    reach = radius + np.linalg.norm(b - a, axis=-1).max() / 2
    pairs = cKDTree((a + b) / 2).sparse_distance_matrix(
        cKDTree(points), reach, output_type="ndarray"
    )
    near = np.zeros((fixed.shape[1] - 1, len(points)), dtype=bool)
    if not len(pairs):
        return near
    step, point = pairs["i"].astype(int), pairs["j"].astype(int)
    ab, ap = (b - a)[step], points[point] - a[step]
    squared = (ab**2).sum(-1)
    along = np.clip((ap * ab).sum(-1) / np.where(squared > 0, squared, 1.0), 0.0, 1.0)
    hit = ((ap - along[:, None] * ab) ** 2).sum(-1) < radius**2
    near[step[hit] % (fixed.shape[1] - 1), point[hit]] = True
    return near


def _profile_timing(
    path: np.ndarray, fixed: np.ndarray, config: RetimingConfig
) -> np.ndarray | None:
    horizon, arc = len(path), _arc(path)
    length = arc[-1]
    largest = min(config.max_step, config.max_speedup * length / (horizon - 1))
    resolution = min(config.resolution, largest / GRID_STEPS)
    grid = np.append(np.arange(0.0, length, resolution), length)
    points = _along(path, arc, grid)  # [M, 2]
    blocked = np.zeros((horizon, len(grid)), dtype=bool)
    if len(fixed):
        near = _near_steps(points, fixed, config.separation + config.margin)
        blocked[:-1] |= near
        blocked[1:] |= near
    width = max(1, int(largest / resolution + 1e-9))
    # Cost of being at grid point m at t: the squared lag behind (or lead on) the plan's own
    # timing, so that a robot nothing blocks keeps the model's timing.
    lag = (grid[None] - arc[:, None]) ** 2  # [H, M]
    cost = np.full(len(grid), np.inf)
    cost[0] = 0.0 if not blocked[0, 0] else np.inf
    came = np.zeros((horizon, len(grid)), dtype=np.int16)
    padded = np.full(len(grid) + width, np.inf)
    # options[m, k] = cost of arriving at m with a step of k = width - j grid points: a view
    # of padded, so it follows each t's costs.
    options = sliding_window_view(padded, width + 1)  # [M, width + 1]
    every = np.arange(len(grid))
    for t in range(1, horizon):
        padded[width:] = cost
        best = options.argmin(axis=1)
        came[t] = width - best
        cost = options[every, best] + lag[t]
        cost[blocked[t]] = np.inf
    if not np.isfinite(cost[-1]):
        return None
    index = np.empty(horizon, dtype=int)
    index[-1] = len(grid) - 1
    for t in range(horizon - 1, 0, -1):
        index[t - 1] = index[t] - came[t, index[t]]
    # The grid makes steps alternate between multiples of the resolution; smoothing the arc
    # length over time evens them (it stays monotone and within max_step), as long as the
    # exact step-wise check still passes.
    for passes in (SMOOTHING_PASSES, SMOOTHING_PASSES // 4, 0):
        candidate = _along(path, arc, _smoothed(grid[index], passes))
        if _apart(candidate, fixed, config.separation):
            return candidate
    return None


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
    positions = np.asarray(positions, dtype=float)
    timing = _delay_timing if config.kind == "delay" else _profile_timing
    order = list(path_order(positions))
    best, best_failed = positions, len(positions) + 1
    for _ in range(config.restarts + 1):
        out, failed = positions.copy(), []
        for rank, robot in enumerate(order):
            done = [r for r in order[:rank] if r not in failed]
            timed = timing(positions[robot], out[done], config)
            if timed is None:
                failed.append(robot)
            else:
                out[robot] = timed
        if len(failed) < best_failed:
            best, best_failed = out, len(failed)
        if not failed:
            break
        order = [failed[0]] + [r for r in order if r != failed[0]]
    return best, best_failed
