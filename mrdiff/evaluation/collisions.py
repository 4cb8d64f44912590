"""Whether a joint plan is collision-free, the measure multi-robot planners are scored by.

A joint plan [N, H, 2] is collision-free when every pair of robots stays at least
rho_agent apart at every state *and* along the straight step between consecutive states
(two robots that swap places between two states never share a state, yet pass through each
other), and no state lies inside a wall (sdf < 0).
"""

from __future__ import annotations

import numpy as np

from mrdiff.evaluation.metrics import RHO_AGENT, pair_step_distances
from mrdiff.maze import Maze

__all__ = ["joint_conflicts"]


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
