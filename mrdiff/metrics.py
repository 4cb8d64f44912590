"""Plan-quality measures of generated trajectories (positions [B, H, 2] in metres).

The wall distance is `Maze.sdf`, the same function the clearance guide differentiates.
"""

from __future__ import annotations

import numpy as np

from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = ["plan_quality", "RHO_OBS"]

RHO_OBS = ROBOT_RADIUS
"""The paper's obstacle interference threshold rho_obs = 0.254 m."""


def plan_quality(
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    *,
    max_step: float,
) -> dict[str, float]:
    """Endpoint errors, wall contact and step sizes of plans [B, H, 2].

    wall_contact_share: share of all timesteps whose centre is within rho_obs of a wall
    (as R_obs); plans_in_wall_share: share of plans with any state inside a wall (sdf < 0);
    step_over_share: share of plans whose largest step exceeds max_step.
    """
    positions = np.asarray(positions, dtype=float)
    clearance = maze.sdf(positions)
    steps = np.linalg.norm(np.diff(positions, axis=1), axis=-1)
    return {
        "start_error_m": float(np.abs(positions[:, 0] - starts).max()),
        "goal_error_m": float(np.abs(positions[:, -1] - goals).max()),
        "wall_contact_share": float((clearance < RHO_OBS).mean()),
        "plans_in_wall_share": float((clearance < 0).any(axis=1).mean()),
        "max_step_m": float(steps.max()),
        "step_over_share": float((steps.max(axis=1) > max_step).mean()),
        "mean_path_length_m": float(steps.sum(axis=1).mean()),
    }
