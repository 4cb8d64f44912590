"""A closed-loop plan follower for the car: pure-pursuit steering and a speed loop on the
plan's timing, vectorised over any number of cars.

A plan is a reference of positions [B, H, 2], state t due at time t * dt (dt: the control
period). At step k the follower

- steers by pure pursuit from the rear axle (the point of the kinematic bicycle model whose
  path curvature is tan(delta) / wheelbase) towards the look-ahead point: the first point of
  the reference, from the one nearest the car onwards, a look-ahead distance away
  (interpolated on the segment that crosses the circle);
- commands the wheel speed v_ref(k) + speed_gain * e_along, where v_ref(k) is the plan's
  speed over [k, k + 1] and e_along how far the car is behind the plan's state k along the
  plan's direction: the car keeps the plan's timing, not only its path.

Past the plan's last state the reference is extended straight along its last direction, so
the look-ahead point stays ahead of a car that arrives.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np

from mrdiff.bounds import Ge, NonNegative, Positive
from mrdiff.sim.car import CarGeometry

__all__ = ["FollowerConfig", "PurePursuit", "plan_headings"]

_EXTENSION_STEP = 0.1  # m between the points of the straight extension past the goal


@dataclass(frozen=True)
class FollowerConfig:
    """Gains of the pure-pursuit follower."""

    lookahead_min: Positive = 0.6
    """Shortest look-ahead distance (m); about two car lengths keeps 7 Hz steering calm."""
    lookahead_time: NonNegative = 0.25
    """Look-ahead distance grows by the plan's speed times this (s)."""
    speed_gain: NonNegative = 2.0
    """Wheel speed added per metre the car is behind the plan's timing (1/s)."""
    window: Annotated[int, Ge(2)] = 40
    """Plan states searched ahead of the current one for the nearest and look-ahead points."""
    start_heading_distance: NonNegative = 0.3
    """The car starts facing the first plan state at least this far (m) from its start; 0:
    the direction of the plan's first move, which a sampled plan's first millimetres can
    point away from its route (docs/decisions.md, "Paths the cars can drive")."""

    def __post_init__(self) -> None:
        if self.start_heading_distance < 0:
            raise ValueError(
                f"start_heading_distance must be >= 0, got {self.start_heading_distance}"
            )
        if self.lookahead_min <= 0 or self.lookahead_time < 0 or self.speed_gain < 0:
            raise ValueError(
                "lookahead_min must be > 0, lookahead_time and speed_gain >= 0; got "
                f"{self.lookahead_min}, {self.lookahead_time}, {self.speed_gain}"
            )
        if self.window < 2:
            raise ValueError(f"window must be >= 2 plan states, got {self.window}")


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(norm, 1e-9), norm[..., 0]


def _last_direction(reference: np.ndarray, *, last: bool) -> np.ndarray:
    """[B, 2]: each plan's direction of travel at its end (last) or start (first move)."""
    steps = np.diff(reference, axis=1)
    moving = np.linalg.norm(steps, axis=-1) > 1e-3
    order = np.arange(steps.shape[1])
    if last:
        index = np.where(moving, order, -1).max(axis=1)
    else:
        index = np.where(moving, order, steps.shape[1]).min(axis=1)
    found = (index >= 0) & (index < steps.shape[1])
    chosen = steps[np.arange(len(steps)), np.clip(index, 0, steps.shape[1] - 1)]
    direction = _unit(chosen)[0]
    return np.where(found[:, None], direction, [1.0, 0.0])


def plan_headings(reference: np.ndarray, distance: float = 0.0) -> np.ndarray:
    """[B]: the yaw at which a car starts each plan: the direction of its first move, or with
    distance > 0 towards its first state at least that far from the start (the first move's
    direction where no state is)."""
    reference = np.asarray(reference, dtype=float)
    direction = _last_direction(reference, last=False)
    if distance > 0:
        offset = reference - reference[:, :1]
        far = np.linalg.norm(offset, axis=-1) >= distance  # [B, H]
        index = np.where(far.any(axis=1), far.argmax(axis=1), 0)
        towards, length = _unit(offset[np.arange(len(reference)), index])
        direction = np.where((length > 0)[:, None], towards, direction)
    return np.arctan2(direction[:, 1], direction[:, 0])


class PurePursuit:
    """Actions (throttle, steering) in [-1, 1] for B cars following references [B, H, 2]."""

    def __init__(
        self,
        reference: np.ndarray,
        dt: float,
        geometry: CarGeometry,
        config: FollowerConfig | None = None,
    ):
        reference = np.asarray(reference, dtype=float)
        if reference.ndim != 3 or reference.shape[-1] != 2 or reference.shape[1] < 2:
            raise ValueError(f"reference must be [B, H >= 2, 2], got {reference.shape}")
        self.config = config or FollowerConfig()
        self.dt, self.geometry = dt, geometry
        self.horizon = reference.shape[1]
        n_extra = int(np.ceil(self._lookahead(geometry.top_speed) / _EXTENSION_STEP)) + 2
        ahead = _last_direction(reference, last=True)
        extra = (
            reference[:, -1:]
            + ahead[:, None] * _EXTENSION_STEP * np.arange(1, n_extra + 1)[None, :, None]
        )
        self.path = np.concatenate([reference, extra], axis=1)  # [B, H + n_extra, 2]
        steps = np.diff(reference, axis=1)
        self.speed = np.linalg.norm(steps, axis=-1) / dt  # [B, H - 1]
        # Direction of the plan at each state: central differences, the last move at the end.
        self.tangent = _unit(self.path[:, 2 : self.horizon + 1] - self.path[:, : self.horizon - 1])[
            0
        ]
        self.tangent = np.concatenate([_unit(steps[:, :1])[0], self.tangent], axis=1)  # [B, H, 2]

    def _lookahead(self, speed: np.ndarray | float) -> np.ndarray:
        return self.config.lookahead_min + self.config.lookahead_time * np.asarray(speed)

    def actions(self, k: int, states: np.ndarray) -> np.ndarray:
        """[B, 2] actions for the period [k, k + 1] from states [B, >= 3] = (x, y, yaw, ...)."""
        if not 0 <= k < self.horizon - 1:
            raise ValueError(f"step k must be in [0, {self.horizon - 2}], got {k}")
        states = np.asarray(states, dtype=float)
        rows = np.arange(len(states))
        position, yaw = states[:, :2], states[:, 2]
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        rear = position - 0.5 * self.geometry.wheelbase * heading
        speed_ref = self.speed[:, k]
        lookahead = self._lookahead(speed_ref)

        # Nearest plan state to the rear axle among [k - 3, k + window], then the first
        # point from there on that is a look-ahead distance away.
        lo = max(k - 3, 0)
        window = self.path[:, lo : k + self.config.window + 1]  # [B, W, 2]
        distance = np.linalg.norm(window - rear[:, None], axis=-1)
        nearest = distance.argmin(axis=1)
        after = np.arange(window.shape[1])[None] >= nearest[:, None]
        outside = after & (distance >= lookahead[:, None])
        found = outside.any(axis=1)
        first = np.where(found, outside.argmax(axis=1), window.shape[1] - 1)
        target = window[rows, first]
        # Interpolate on the segment (first - 1, first) to the look-ahead circle.
        inside = found & (first > nearest)
        a = window[rows, np.maximum(first - 1, 0)] - rear
        d = target - rear - a
        qa = (d * d).sum(-1)
        qb = 2 * (a * d).sum(-1)
        qc = (a * a).sum(-1) - lookahead**2
        root = (-qb + np.sqrt(np.maximum(qb * qb - 4 * qa * qc, 0))) / np.maximum(2 * qa, 1e-12)
        target = np.where(inside[:, None], rear + a + np.clip(root, 0, 1)[:, None] * d, target)

        # Pure pursuit: curvature 2 sin(alpha) / distance to the target point.
        to_target = target - rear
        alpha = np.arctan2(to_target[:, 1], to_target[:, 0]) - yaw
        reach = np.maximum(np.linalg.norm(to_target, axis=-1), 1e-6)
        delta = np.arctan(2 * self.geometry.wheelbase * np.sin(alpha) / reach)
        steering = delta / self.geometry.max_steer

        # Speed loop on the plan's timing.
        behind = ((self.path[:, k] - position) * self.tangent[:, k]).sum(-1)
        wheel_speed = np.clip(speed_ref + self.config.speed_gain * behind, 0, None)
        throttle = wheel_speed / self.geometry.top_speed
        return np.clip(np.stack([throttle, steering], axis=-1), -1.0, 1.0)
