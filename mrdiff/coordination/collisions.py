"""Whether a joint plan is collision-free, the measure multi-robot planners are scored by.

A joint plan [N, H, 2] is collision-free when every pair of robots stays at least
rho_agent apart at every state *and* along the straight step between consecutive states
(two robots that swap places between two states never share a state, yet pass through each
other), and no state lies inside a wall (sdf < 0).
"""

from __future__ import annotations

import numpy as np

from mrdiff.maze import Maze
from mrdiff.metrics import RHO_AGENT

__all__ = ["step_distances", "pair_step_distances", "joint_conflicts"]


def step_distances(relative: np.ndarray) -> np.ndarray:
    """[..., H - 1]: the closest approach over each step of relative positions [..., H, 2],
    the minimum over s in [0, 1] of |r_t + s (r_t+1 - r_t)|, both robots moving on straight
    lines at constant speed between their states."""
    start, change = relative[..., :-1, :], np.diff(relative, axis=-2)
    squared = (change**2).sum(axis=-1)
    along = -(start * change).sum(axis=-1) / np.where(squared > 0, squared, 1.0)
    closest = start + np.clip(along, 0.0, 1.0)[..., None] * change
    return np.linalg.norm(closest, axis=-1)


def pair_step_distances(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest approach of every pair over every step of a joint plan [N, H, 2]: pairs
    [P, 2] with i < j, and their `step_distances` [P, H - 1]."""
    positions = np.asarray(positions, dtype=float)
    i, j = np.triu_indices(positions.shape[0], k=1)
    return np.stack([i, j], axis=1), step_distances(positions[i] - positions[j])


def joint_conflicts(
    positions: np.ndarray, maze: Maze, *, separation: float = RHO_AGENT
) -> dict[str, float | int | bool]:
    """The collision measures of one joint plan [N >= 2, H, 2].

    collision_free: no pair closer than `separation` at a state or along a step, no state
    inside a wall; conflicting_pairs: pairs that come closer than `separation`;
    first_conflict_t: the first step t (the state t or the step t -> t + 1) with a pair
    conflict or a state in a wall, -1 when there is none; min_step_separation_m: the closest
    approach over all pairs and steps."""
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[-1] != 2 or positions.shape[0] < 2:
        raise ValueError(f"positions must be [N >= 2, H, 2], got {positions.shape}")
    _, distances = pair_step_distances(positions)
    pair_hits = distances < separation  # [P, H - 1]
    wall_hits = maze.sdf(positions) < 0  # [N, H]
    hits = np.zeros(positions.shape[1], dtype=bool)
    hits[:-1] |= pair_hits.any(axis=0)
    hits |= wall_hits.any(axis=0)
    first = int(np.argmax(hits)) if hits.any() else -1
    return {
        "collision_free": not hits.any(),
        "conflicting_pairs": int(pair_hits.any(axis=1).sum()),
        "first_conflict_t": first,
        "min_step_separation_m": float(distances.min()),
    }
