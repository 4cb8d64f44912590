"""The interference oracle: what R_agent a scenario shows when every robot drives its
shortest route, with no learned model in the loop.

Each robot follows `Maze.geodesic(goal).route(start)`, smoothed by a moving average over
`smooth` grid cells, under one of two timings:
  "rest"  driven at `step` metres a control step and held at the goal once there (arrive,
          then rest);
  "span"  resampled evenly in arc length to the horizon, so that every robot arrives at
          t = H-1 (the data contract: trajectories span the horizon).
It is the quick design check for a maze and scenario, and the ceiling a learned baseline
can be compared against (`python -m benchmarks.tools.interference_oracle`).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from mrdiff.evaluation.metrics import interference
from mrdiff.maze import Maze

__all__ = ["Timing", "TIMINGS", "shortest_route", "route_plan", "oracle_plans", "oracle_metrics"]

Timing = Literal["rest", "span"]
TIMINGS: tuple[Timing, ...] = ("rest", "span")


def shortest_route(
    maze: Maze,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    resolution: float = 0.25,
    clearance: float = 0.3,
    smooth: int = 9,
) -> np.ndarray:
    """Polyline [K, 2] from start exactly to goal along the geodesic route, smoothed."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    field = maze.geodesic(goal, resolution=resolution, clearance=clearance)
    if not np.isfinite(field.distance_at(start)):
        raise ValueError(f"maze {maze.name!r}: no route from {start.tolist()} to {goal.tolist()}")
    path = np.vstack([start, field.route(start), goal])
    if smooth > 1 and len(path) > 2:
        # Edge padding keeps the ends in place; the exact endpoints are written back below.
        padded = np.pad(path, ((smooth // 2, smooth // 2), (0, 0)), mode="edge")
        kernel = np.ones(smooth) / smooth
        path = np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in (0, 1)], -1)
        path[0], path[-1] = start, goal
    return path


def arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative length [K] along a polyline [K, 2], 0 at its first point."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=-1))])


def at_arc_length(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points [len(s), 2] at arc lengths s along the polyline (clipped to its ends)."""
    along = arc_length(path)
    return np.stack([np.interp(s, along, path[:, k]) for k in (0, 1)], axis=-1)


def route_plan(path: np.ndarray, horizon: int, timing: Timing, *, step: float = 0.42):
    """States [H, 2] along the polyline under the timing (see the module docstring)."""
    length = arc_length(path)[-1]
    if timing == "span":
        s = np.linspace(0.0, length, horizon)
    elif timing == "rest":
        s = np.minimum(np.arange(horizon) * step, length)
    else:
        raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")
    return at_arc_length(path, s)


def oracle_plans(
    maze: Maze, starts: np.ndarray, goals: np.ndarray, *, horizon: int, timing: Timing, **route
) -> np.ndarray:
    """Joint plan [N, H, 2]: every robot on its own shortest route under `timing`."""
    return np.stack(
        [
            route_plan(shortest_route(maze, s, g, **route), horizon, timing)
            for s, g in zip(starts, goals, strict=True)
        ]
    )


def oracle_metrics(
    maze: Maze, starts: np.ndarray, goals: np.ndarray, *, horizon: int, timing: Timing, **route
) -> dict[str, float]:
    """`mrdiff.evaluation.metrics.interference` of the oracle's joint plan."""
    plans = oracle_plans(maze, starts, goals, horizon=horizon, timing=timing, **route)
    return interference(plans, np.asarray(goals, dtype=float), maze)
