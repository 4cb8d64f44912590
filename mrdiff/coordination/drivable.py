"""Sampled paths smoothed towards what a front-steered car can drive.

The model's paths pass the criterion's speed and acceleration limits, yet many turn tighter
than the car can: hooks of a few centimetres next to the inpainted start, kinks between
(docs/decisions.md, "Paths the cars can drive"). A car cannot turn on the spot, so its pure
pursuit cuts such a turn and touches a wall or a car. `smooth_paths` takes a moving average
of each path over arc length, pinned at both ends, and blends it in only where the smoothed
path keeps `clearance` from every wall; each state keeps its share of the path's length, so
the path's own timing is kept.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter1d, uniform_filter1d

from mrdiff.coordination.retiming import arc_lengths, points_along
from mrdiff.evaluation.validity import swept_clearance
from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = ["SPACING", "smooth_path", "smooth_paths"]

SPACING = 0.05
"""Arc length (m) between the points the moving average is taken over."""
BLEND_PASSES = 4
"""Times the blend is narrowed where the smoothed path comes too near a wall."""


def _moving_average(points: np.ndarray, width: int) -> np.ndarray:
    """points [K, 2] averaged over `width` neighbours (odd), the ends padded with themselves
    and written back exactly."""
    padded = np.pad(points, ((width // 2, width // 2), (0, 0)), mode="edge")
    kernel = np.ones(width) / width
    out = np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in (0, 1)], axis=-1)
    out[0], out[-1] = points[0], points[-1]
    return out


def smooth_path(
    path: np.ndarray,
    maze: Maze,
    window: float,
    *,
    clearance: float,
    radius: float = ROBOT_RADIUS,
) -> np.ndarray:
    """The path [H, 2] averaged over `window` m of arc length where that keeps `clearance`
    from every wall (blended back to the path where it does not), each state at the same
    share of the length; the path itself when window is 0, when it does not move, or when
    the smoothed path would bring the body (`radius`) nearer a wall along a step."""
    path = np.asarray(path, dtype=float)
    arc = arc_lengths(path)
    length = arc[-1]
    width = int(window / SPACING) // 2 * 2 + 1
    if width < 3 or length < 2 * SPACING:
        return path.copy()
    s = np.linspace(0.0, length, int(np.ceil(length / SPACING)) + 1)
    raw = points_along(path, arc, s)
    average = _moving_average(raw, width)
    blend = np.ones(len(s))
    for _ in range(BLEND_PASSES):
        smoothed = raw + blend[:, None] * (average - raw)
        near = maze.sdf(smoothed) < clearance
        if not near.any():
            break
        blend[near] = 0.0
        # Ramps in and out over the window, so the blend bends the path no sharper itself.
        blend = uniform_filter1d(minimum_filter1d(blend, width), width)
    smoothed = raw + blend[:, None] * (average - raw)
    along = arc_lengths(smoothed)
    out = points_along(smoothed, along, arc / length * along[-1])
    out[0], out[-1] = path[0], path[-1]
    if swept_clearance(maze, out[None])[0] < min(radius, swept_clearance(maze, path[None])[0]):
        return path.copy()
    return out


def smooth_paths(paths: np.ndarray, maze: Maze, window: float, *, clearance: float) -> np.ndarray:
    """`smooth_path` of each path [N, H, 2]."""
    paths = np.asarray(paths, dtype=float)
    if window <= 0:
        return paths.copy()
    return np.array([smooth_path(p, maze, window, clearance=clearance) for p in paths]).reshape(
        paths.shape
    )
