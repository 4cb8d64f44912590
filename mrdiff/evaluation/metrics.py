"""Interference rates of multi-robot plans and plan-quality measures of generated trajectories.

Positions are in metres. The wall distance is `Maze.sdf` (outer boundary included), the same
function the clearance guide differentiates. Definitions (the paper's; docs/architecture.md,
"Metrics"):
T_agent(i) = #{t : min_{j != i} |p_i(t) - p_j(t)| < rho_agent}, R_agent = 100 mean_i T_agent(i) / H;
R_obs likewise with sdf(p_i(t)) < rho_obs. The closest approach of two robots along a step
(`step_distances`) is what the collision checks and the success criterion read.
"""

from __future__ import annotations

import numpy as np

from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS, SimConfig, car_geometry

__all__ = [
    "plan_quality",
    "max_plan_step",
    "step_ratios",
    "interference",
    "nearest_neighbour_distance",
    "step_distances",
    "pair_step_distances",
    "RHO_OBS",
    "RHO_AGENT",
]

RHO_OBS = ROBOT_RADIUS
"""The paper's obstacle interference threshold rho_obs = 0.254 m (one robot radius)."""
RHO_AGENT = 2 * ROBOT_RADIUS
"""The paper's agent interference threshold rho_agent = 0.508 m (two radii: bumpers touch)."""


def max_plan_step(factor: float = 1.5) -> float:
    """factor x the car's top speed x the control period: the largest believable step (m)."""
    return factor * car_geometry().top_speed * SimConfig().control_period


def nearest_neighbour_distance(positions: np.ndarray) -> np.ndarray:
    """[N, H]: each robot's distance to its closest other robot at each step, of [N, H, 2]."""
    n = len(positions)
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=-1)  # [N, N, H]
    gaps[np.arange(n), np.arange(n)] = np.inf
    return gaps.min(axis=1)


def interference(positions: np.ndarray, goals: np.ndarray, maze: Maze) -> dict[str, float]:
    """Metrics of one joint plan: positions [N, H, 2] of N >= 2 robots, goals [N, 2].

    r_agent, r_obs in percent; min_separation_m over all pairs and timesteps; goal_error_m
    the largest end-to-goal distance; path_length_m the mean over robots; in_wall_pct the
    share of robots whose plan has a state inside a wall (sdf < 0).
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[-1] != 2 or positions.shape[0] < 2:
        raise ValueError(f"positions must be [N >= 2, H, 2], got {positions.shape}")
    if not np.isfinite(positions).all():
        raise ValueError("positions hold NaN or inf: the interference rates are undefined")
    horizon = positions.shape[1]
    nearest = nearest_neighbour_distance(positions)
    t_agent = (nearest < RHO_AGENT).sum(axis=1)
    clearance = maze.sdf(positions)
    t_obs = (clearance < RHO_OBS).sum(axis=1)
    steps = np.linalg.norm(np.diff(positions, axis=1), axis=-1)
    return {
        "r_agent": float(100 * t_agent.mean() / horizon),
        "r_obs": float(100 * t_obs.mean() / horizon),
        "min_separation_m": float(nearest.min()),
        "goal_error_m": float(np.linalg.norm(positions[:, -1] - goals, axis=-1).max()),
        "path_length_m": float(steps.sum(axis=1).mean()),
        "in_wall_pct": float(100 * (clearance < 0).any(axis=1).mean()),
    }


def step_ratios(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step lengths [B, H - 1] of plans [B, H, 2], and each plan's largest step over its own
    median step [B] (a jump, e.g. next to an inpainted end)."""
    steps = np.linalg.norm(np.diff(positions, axis=1), axis=-1)
    return steps, steps.max(axis=1) / np.maximum(np.median(steps, axis=1), 1e-9)


def plan_quality(
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    *,
    max_step: float,
    jump_ratio: float = 3.0,
) -> dict[str, float]:
    """Endpoint errors, wall contact and step sizes of single-robot plans [B, H, 2].

    wall_contact_share: share of all timesteps whose centre is within rho_obs of a wall
    (as R_obs); plans_in_wall_share: share of plans with any state inside a wall (sdf < 0);
    step_over_share: share of plans whose largest step exceeds max_step; max_step_ratio: the
    largest step over its own plan's median step (a jump, e.g. next to an inpainted end),
    the largest over plans; jump_share: share of plans whose ratio exceeds `jump_ratio`.
    """
    positions = np.asarray(positions, dtype=float)
    clearance = maze.sdf(positions)
    steps, ratio = step_ratios(positions)
    return {
        "start_error_m": float(np.abs(positions[:, 0] - starts).max()),
        "goal_error_m": float(np.abs(positions[:, -1] - goals).max()),
        "wall_contact_share": float((clearance < RHO_OBS).mean()),
        "plans_in_wall_share": float((clearance < 0).any(axis=1).mean()),
        "max_step_m": float(steps.max()),
        "step_over_share": float((steps.max(axis=1) > max_step).mean()),
        "max_step_ratio": float(ratio.max()),
        "jump_share": float((ratio > jump_ratio).mean()),
        "mean_path_length_m": float(steps.sum(axis=1).mean()),
    }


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
