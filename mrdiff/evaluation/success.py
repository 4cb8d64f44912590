"""The one success criterion of a joint plan, as a car team needs it.

A joint plan, positions [N, H, 2] every control period, succeeds when
- pair: every pair of robots stays `separation` apart (two radii: the bodies do not touch) at
  every state and along every step, both robots moving straight at constant speed;
- wall: every robot is wall-safe (`mrdiff.evaluation.validity.swept_clearance`: every step
  swept as a segment keeps the body radius from every wall and the arena's edge);
- dynamics: every robot's speed and accelerations stay within the car's measured limits at
  every step (`mrdiff.sim.limits.check_dynamics`, from rest);
- goal: every robot ends within `goal_tolerance` of its goal;
- time: it was found within `time_limit` seconds, every attempt counted.
A failed plan is counted by its first failing reason in that order (`FAILURE_REASONS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mrdiff.evaluation.metrics import pair_step_distances
from mrdiff.evaluation.validity import swept_clearance
from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS, SimConfig
from mrdiff.sim.limits import CarLimits, check_dynamics

__all__ = [
    "FAILURE_REASONS",
    "SuccessCriterion",
    "joint_success",
    "robot_checks",
    "failure_reason",
]

FAILURE_REASONS = ("pair", "wall", "dynamics", "goal", "time")


@dataclass(frozen=True)
class SuccessCriterion:
    """What a joint plan must keep to succeed (defaults: the car and MMD's time limit)."""

    separation: float = 2 * ROBOT_RADIUS
    """Least distance between two robots' centres at every state and along every step (m)."""
    radius: float = ROBOT_RADIUS
    """The body's radius, kept from every wall (m)."""
    limits: CarLimits = field(default_factory=CarLimits)
    """The car's speed and acceleration limits."""
    limits_tolerance: float = 0.05
    """Share above the limits that still passes (their rounding down)."""
    control_period: float = SimConfig().control_period
    """Seconds between two states of a plan."""
    goal_tolerance: float = 0.05
    """Largest distance of a robot's last state to its goal (m)."""
    time_limit: float = 60.0
    """Seconds a joint plan may take to find, every attempt counted (MMD's limit)."""

    def __post_init__(self) -> None:
        for name in ("separation", "radius", "control_period", "goal_tolerance", "time_limit"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"SuccessCriterion.{name} must be positive, got {value}")
        if not self.limits_tolerance >= 0:
            raise ValueError(
                f"SuccessCriterion.limits_tolerance must be >= 0, got {self.limits_tolerance}"
            )


def robot_checks(
    positions: np.ndarray, maze: Maze, criterion: SuccessCriterion
) -> dict[str, np.ndarray]:
    """Each robot's own part of the criterion, of positions [N, H, 2]: its least wall
    clearance over every swept step ("clearance_m" [N]), whether that keeps its body off the
    walls ("wall_safe" [N]) and whether it keeps the car's limits ("within_limits" [N])."""
    clearance = swept_clearance(maze, positions)
    dynamics = check_dynamics(
        positions,
        criterion.control_period,
        criterion.limits,
        criterion.limits_tolerance,
    )
    return {
        "clearance_m": clearance,
        "wall_safe": clearance >= criterion.radius,
        "within_limits": np.asarray(dynamics["within_limits"], dtype=bool),
    }


def joint_success(
    positions: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    *,
    seconds: float | None = None,
    criterion: SuccessCriterion | None = None,
) -> dict[str, float | int | bool | str]:
    """The criterion's verdict on one joint plan [N, H, 2] with goals [N, 2]; seconds is the
    time it took to find (None: not counted against the time limit).

    success; failure: the first failing reason of FAILURE_REASONS ("" on success); each
    reason's own flag (pair_ok, wall_ok, dynamics_ok, goal_ok, time_ok); and the measures
    behind them: min_pair_distance_m (inf for one robot), min_wall_clearance_m,
    wall_unsafe_robots, over_limit_robots, max_goal_error_m."""
    criterion = criterion or SuccessCriterion()
    positions = np.asarray(positions, dtype=float)
    goals = np.asarray(goals, dtype=float)
    if positions.ndim != 3 or positions.shape[-1] != 2 or positions.shape[1] < 2:
        raise ValueError(f"positions must be [N, H >= 2, 2], got {positions.shape}")
    if goals.shape != (positions.shape[0], 2):
        raise ValueError(f"goals must be [{positions.shape[0]}, 2], got {goals.shape}")
    if not np.isfinite(positions).all():
        raise ValueError("positions hold NaN or inf: the criterion is undefined")
    robots = robot_checks(positions, maze, criterion)
    if len(positions) >= 2:
        _, distances = pair_step_distances(positions)
        min_pair = float(distances.min())
    else:
        min_pair = float("inf")
    goal_error = np.linalg.norm(positions[:, -1] - goals, axis=-1)
    flags = {
        "pair_ok": min_pair >= criterion.separation,
        "wall_ok": bool(robots["wall_safe"].all()),
        "dynamics_ok": bool(robots["within_limits"].all()),
        "goal_ok": bool((goal_error <= criterion.goal_tolerance).all()),
        "time_ok": seconds is None or seconds <= criterion.time_limit,
    }
    return {
        "success": all(flags.values()),
        "failure": failure_reason(flags),
        **flags,
        "min_pair_distance_m": min_pair,
        "min_wall_clearance_m": float(robots["clearance_m"].min()),
        "wall_unsafe_robots": int((~robots["wall_safe"]).sum()),
        "over_limit_robots": int((~robots["within_limits"]).sum()),
        "max_goal_error_m": float(goal_error.max()),
    }


def failure_reason(flags: dict[str, bool]) -> str:
    """The first reason of FAILURE_REASONS whose flag ({reason}_ok) is False; "" if none."""
    for reason in FAILURE_REASONS:
        if not flags[f"{reason}_ok"]:
            return reason
    return ""
