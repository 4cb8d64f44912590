"""Lanes: each robot's path shifted to the right of its direction of travel (keep right).

Two groups that meet head-on in a corridor both take the route the model learnt, on one line;
a timing can then keep them apart only by making one group wait for the other's whole passage.
With every path shifted by `offset` to its right, opposing streams pass on lanes 2 * offset
apart, and only robots going the same way share a lane. The shift shrinks where a wall on the
right is nearer than `clearance`, and it ramps to nothing within `ramp` of the start and the
goal, which stay exact.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter1d, uniform_filter1d

from mrdiff.evaluation.validity import swept_clearance
from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = ["keep_right", "in_lane", "lane_alternatives"]

# Timesteps over which the direction of travel is averaged, and the shift evened out.
DIRECTION_WINDOW = 15
SHIFT_WINDOW = 9
# Shifts tried between 0 and the offset, at each state.
SHIFT_LEVELS = 9


def keep_right(
    path: np.ndarray, maze: Maze, offset: float, *, clearance: float, ramp: float = 1.0
) -> np.ndarray:
    """The path [H, 2] shifted up to `offset` (m) to its right. At each state the shift is at
    most the largest of SHIFT_LEVELS levels that, with every smaller level, keeps `clearance`
    from every wall (a state already nearer is not shifted); a shift between two levels is
    not measured, so a caller judges the shifted path's wall safety (the model planner does)."""
    path = np.asarray(path, dtype=float)
    if offset <= 0 or len(path) < 3:
        return path.copy()
    smooth = uniform_filter1d(path, DIRECTION_WINDOW, axis=0, mode="nearest")
    direction = np.gradient(smooth, axis=0)
    norm = np.linalg.norm(direction, axis=1, keepdims=True)
    direction = np.divide(direction, norm, out=np.zeros_like(direction), where=norm > 0)
    right = np.stack([direction[:, 1], -direction[:, 0]], axis=1)
    levels = np.linspace(0.0, offset, SHIFT_LEVELS)
    clear = np.stack([maze.sdf(path + level * right) >= clearance for level in levels], axis=1)
    # The largest level with every smaller one clear too: the shift never jumps a wall.
    reachable = np.cumprod(clear, axis=1).sum(axis=1)
    shift = levels[np.maximum(reachable, 1) - 1]
    shift = minimum_filter1d(shift, SHIFT_WINDOW, mode="nearest")
    shift = uniform_filter1d(shift, SHIFT_WINDOW, mode="nearest")
    home = np.minimum(
        np.linalg.norm(path - path[0], axis=1), np.linalg.norm(path - path[-1], axis=1)
    )
    shift = shift * np.clip(home / ramp, 0.0, 1.0) if ramp > 0 else shift
    shift[0] = shift[-1] = 0.0
    return path + shift[:, None] * right


def in_lane(
    path: np.ndarray, maze: Maze, offset: float, *, clearance: float, ramp: float = 1.0
) -> np.ndarray:
    """The path [H, 2] shifted `offset` (m) to its right, or -offset to its left when offset
    is negative (`keep_right` of the path driven backwards); 0 leaves it as it is."""
    path = np.asarray(path, dtype=float)
    if offset >= 0:
        return keep_right(path, maze, offset, clearance=clearance, ramp=ramp)
    return keep_right(path[::-1], maze, -offset, clearance=clearance, ramp=ramp)[::-1].copy()


def lane_alternatives(
    paths: np.ndarray,
    maze: Maze,
    offsets: tuple[float, ...],
    *,
    clearance: float,
    radius: float = ROBOT_RADIUS,
) -> list[np.ndarray]:
    """For each path [N, H, 2], its shifts by each of `offsets` (`in_lane`) that keep the
    body (`radius`) off every wall along every step and differ from the path, in the order
    given: [A_i, H, 2] each (A_i may be 0), the lanes a timing may move a robot to when its
    own path finds none."""
    paths = np.asarray(paths, dtype=float)
    shifted = np.array(
        [[in_lane(path, maze, offset, clearance=clearance) for offset in offsets] for path in paths]
    ).reshape(len(paths), len(offsets), *paths.shape[1:])
    moved = np.abs(shifted - paths[:, None]).max(axis=(2, 3), initial=0.0) > 1e-9
    lanes = shifted.reshape(-1, *paths.shape[1:])
    safe = swept_clearance(maze, lanes).reshape(moved.shape) >= radius if len(lanes) else moved
    return [robot[keep] for robot, keep in zip(shifted, moved & safe, strict=True)]
