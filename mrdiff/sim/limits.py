"""What the simulated car can do, measured in MuJoCo, and a dynamics check of plans against it.

A plan is positions [B, H, 2] sampled every control period dt, row 0 the start at rest.
`plan_dynamics` reads its speeds and accelerations off finite differences:

- speed of step k (rows k -> k+1): v[k] = |p[k+1] - p[k]| / dt, the mean speed over the period;
- acceleration between steps k and k+1: a = (u[k+1] - u[k]) / dt with u the step velocities,
  split along and across the mean heading (the bisector of the two step directions, turned
  by theta): longitudinal (v[k+1] - v[k]) cos(theta/2) / dt, lateral
  (v[k] + v[k+1]) sin(theta/2) / dt, about the mean speed times the heading rate. The two
  parts are exactly the components of the second difference;
- a step shorter than MIN_HEADING_STEP has no heading: next to it theta counts as 0;
- the start at rest: a step of speed 0 stands before row 0, so the first step counts as an
  acceleration v[0] / dt (optionally a step of speed 0 after the last row, a stop). The same
  rule as between any two steps; it is lenient on the first step alone, which a uniform start
  covers as a dt^2 / 2 and this reads as a / 2 (a first step up to 2 cm too long passes at
  full throttle and 0.14 s).

`measure_car_limits` measures the limits on the real MuJoCo car with exactly these finite
differences, so that the car's own runs sit at the limits a plan is held to.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from mrdiff.sim.batch import BatchSim
from mrdiff.sim.car import SimConfig
from mrdiff.sim.worlds import car_prefix, open_world

__all__ = [
    "CarLimits",
    "CarMeasurement",
    "TurnRun",
    "MIN_HEADING_STEP",
    "measure_car",
    "measure_car_limits",
    "plan_dynamics",
    "within_limits",
    "check_dynamics",
    "car_dynamics",
]

MIN_HEADING_STEP = 1e-3
"""Steps shorter than this (m) have no heading (the dataset's held rows are as short)."""

TURN_THROTTLES = (0.1, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0)
"""Throttles of the full-steer runs: the lateral limit is looked for over these speeds."""


@dataclass(frozen=True)
class CarLimits:
    """The car's dynamic limits, in the finite differences of `plan_dynamics`.

    The defaults are the figures measured at the default SimConfig (0.14 s control period),
    rounded down to 2 significant figures; `benchmarks.studies.car_limits` measures them.
    """

    top_speed: float = 2.9
    """Steady speed at full throttle, straight on flat ground (m/s). Measured 2.985, the rim
    speed being 3.0."""
    accel_from_rest: float = 2.2
    """Longitudinal acceleration at full throttle from a reset standstill (m/s^2): the largest
    control-period finite difference of speed on the way to top speed, the start included,
    i.e. what a plan's steps are compared with. Measured 2.24, on the second step, as the
    wheels spun up in the 0.04 s the reset car drops onto the ground; 2.09 sustained."""
    braking: float = 2.0
    """Deceleration from top speed when commanded to stop (m/s^2): throttle 0, i.e. every
    wheel's velocity servo targets 0 rad/s, at the same torque cap as when accelerating. The
    largest control-period finite difference; measured 2.09."""
    lateral: float = 5.3
    """Steady lateral acceleration v^2 / R at full steer (m/s^2), at the throttle where it is
    largest: full throttle, since it grows with speed while the car understeers (its radius
    from 0.71 m at 0.3 m/s to 1.37 m) and the turn's speed saturates at 2.7 m/s. Measured
    5.40; step to step it jitters up to 7.7."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not value > 0:  # also refuses NaN
                raise ValueError(f"CarLimits.{f.name} must be positive, got {value}")


def plan_dynamics(
    positions: np.ndarray,
    control_period: float,
    *,
    start_at_rest: bool = True,
    end_at_rest: bool = False,
    min_step: float = MIN_HEADING_STEP,
) -> dict[str, np.ndarray]:
    """Per plan of positions [B, H, 2] (m) sampled every control_period (s): the largest
    "speed" (m/s), "accel" and "decel" (longitudinal, m/s^2, both >= 0) and "lateral"
    (m/s^2, >= 0), each an array [B]; the discretisation is the module docstring's.

    start_at_rest: row 0 is a standstill, so the first step is an acceleration from 0.
    end_at_rest: the car stops at the last row, so the last step is a deceleration to 0
    (off by default: the dataset's trajectories arrive at their goal moving).
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 3 or p.shape[-1] != 2 or p.shape[1] < 1:
        raise ValueError(f"positions must be [B, H >= 1, 2], got shape {p.shape}")
    if not control_period > 0:
        raise ValueError(f"control_period must be positive, got {control_period}")
    dt = control_period
    n_plans = p.shape[0]
    step = np.diff(p, axis=1)  # [B, H-1, 2]
    length = np.linalg.norm(step, axis=-1)
    speed = length / dt
    zeros = np.zeros((n_plans, 0))
    if step.shape[1] >= 2:
        v0, v1 = speed[:, :-1], speed[:, 1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = step / length[..., None]
        cos = np.clip(np.sum(unit[:, :-1] * unit[:, 1:], axis=-1), -1.0, 1.0)
        headed = (length[:, :-1] >= min_step) & (length[:, 1:] >= min_step)
        cos = np.where(headed, cos, 1.0)
        along = (v1 - v0) * np.sqrt((1 + cos) / 2) / dt  # cos(theta / 2)
        across = (v1 + v0) * np.sqrt((1 - cos) / 2) / dt  # sin(theta / 2)
    else:
        along = across = zeros
    # Rest before the first row (and after the last): a step of speed 0, no heading.
    ends = [along]
    if start_at_rest and speed.shape[1]:
        ends.insert(0, speed[:, :1] / dt)
    if end_at_rest and speed.shape[1]:
        ends.append(-speed[:, -1:] / dt)
    along = np.concatenate(ends, axis=1)

    def largest(x: np.ndarray) -> np.ndarray:
        return x.max(axis=1, initial=0.0)  # 0 for a plan without steps; NaN stays NaN

    return {
        "speed": largest(speed),
        "accel": largest(along),
        "decel": largest(-along),
        "lateral": largest(across),
    }


def within_limits(
    positions: np.ndarray,
    control_period: float,
    limits: CarLimits | None = None,
    tolerance: float = 0.05,
    **rest: bool,
) -> np.ndarray:
    """bool [B]: True where the plan's every step keeps its speed, longitudinal acceleration
    and deceleration and lateral acceleration within `limits` (default CarLimits()) times
    (1 + tolerance). The 5 % default covers the defaults' rounding down, not more; a plan with
    a NaN is never within limits. `rest`: start_at_rest, end_at_rest (`plan_dynamics`)."""
    return check_dynamics(positions, control_period, limits, tolerance, **rest)["within_limits"]


def check_dynamics(
    positions: np.ndarray,
    control_period: float,
    limits: CarLimits | None = None,
    tolerance: float = 0.05,
    *,
    start_at_rest: bool = True,
    end_at_rest: bool = False,
) -> dict[str, np.ndarray]:
    """`plan_dynamics`' per-plan figures with "within_limits" [B] (`within_limits`' verdict)."""
    limits = limits or CarLimits()
    if not tolerance >= 0:
        raise ValueError(f"tolerance must be >= 0, got {tolerance}")
    dyn = plan_dynamics(
        positions, control_period, start_at_rest=start_at_rest, end_at_rest=end_at_rest
    )
    scale = 1 + tolerance
    dyn["within_limits"] = (
        (dyn["speed"] <= limits.top_speed * scale)
        & (dyn["accel"] <= limits.accel_from_rest * scale)
        & (dyn["decel"] <= limits.braking * scale)
        & (dyn["lateral"] <= limits.lateral * scale)
    )
    return dyn


def car_dynamics(
    limits: CarLimits | None = None, control_period: float | None = None
) -> Callable[[np.ndarray], dict[str, np.ndarray]]:
    """positions -> `check_dynamics` at the car's limits and control period (defaults: the
    measured CarLimits and SimConfig's period): the `dynamics` that `plan_validity` takes."""
    period = SimConfig().control_period if control_period is None else control_period
    return functools.partial(check_dynamics, control_period=period, limits=limits)


# --- measurement ------------------------------------------------------------------------


@dataclass(frozen=True)
class TurnRun:
    """One full-steer run at a fixed throttle, over its steady window."""

    throttle: float
    speed: float
    """Mean speed (m/s): path length over time."""
    radius: float
    """Mean speed over mean heading rate (m)."""
    lateral: float
    """Steady v^2 / R = mean speed times mean heading rate (m/s^2)."""
    peak_lateral: float
    """Largest per-step lateral acceleration of `plan_dynamics` (m/s^2): the step-to-step
    jitter around the steady figure."""
    max_tilt: float
    """Largest angle between chassis up axis and the vertical over the whole run (rad)."""


@dataclass(frozen=True)
class CarMeasurement:
    """What `measure_car` saw, for `benchmarks.studies.car_limits` to print."""

    limits: CarLimits
    control_period: float
    sustained_accel: float
    """Median control-period acceleration while under 90 % of top speed (m/s^2)."""
    time_to_90: float
    """Seconds from standstill to 90 % of top speed."""
    stop_distance: float
    """Metres from the stop command at top speed to standstill."""
    turns: tuple[TurnRun, ...]


def _tilt(batch: BatchSim) -> np.ndarray:
    adr = batch.model.joint(f"{car_prefix(0)}root").qposadr[0]
    x, y = batch.qpos[:, adr + 4], batch.qpos[:, adr + 5]  # quaternion (w, x, y, z)
    return np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))


def measure_car(
    sim: SimConfig | None = None,
    *,
    throttles: Sequence[float] = TURN_THROTTLES,
    drive_seconds: float = 7.0,
    turn_seconds: float = 15.0,
    window_seconds: float = 8.0,
) -> CarMeasurement:
    """Drive one car per world on open ground: world 0 at full throttle straight from rest for
    drive_seconds, then throttle 0 (stop) until the end; one world per throttle at full steer
    for turn_seconds, whose last window_seconds are its steady state. Every car starts from
    BatchSim.reset, as episodes do. Takes well under a second at the defaults."""
    sim = sim or SimConfig()
    dt = sim.control_period
    drive, total = round(drive_seconds / dt), round(turn_seconds / dt)
    window = round(window_seconds / dt)
    if not (2 <= window < total and 2 <= drive < total):
        raise ValueError(
            f"window_seconds {window_seconds} and drive_seconds {drive_seconds} must each span "
            f"2 control periods or more and be shorter than turn_seconds {turn_seconds}"
        )
    n = 1 + len(throttles)
    batch = BatchSim(open_world(1, sim), n, 1, sim)
    batch.reset(np.arange(n), np.zeros((n, 1, 3)))
    actions = np.zeros((n, 1, 2))
    actions[0, 0, 0] = 1.0
    actions[1:, 0, 0] = throttles
    actions[1:, 0, 1] = 1.0
    states, tilt = [batch.states()[:, 0].copy()], np.zeros(n)
    for k in range(total):
        if k == drive:
            actions[0, 0, 0] = 0.0  # stop: every wheel's servo targets 0 rad/s
        batch.step(actions)
        states.append(batch.states()[:, 0].copy())
        tilt = np.maximum(tilt, _tilt(batch))
    if errors := batch.errors():
        raise RuntimeError(f"MuJoCo failed while measuring the car: {errors}")
    states = np.array(states).transpose(1, 0, 2)  # [world, T+1, (x, y, yaw, vx, vy)]
    xy = states[..., :2]

    straight = xy[0]
    speed = np.linalg.norm(np.diff(straight, axis=0), axis=-1) / dt  # per step
    settle = min(round(2.0 / dt), drive)  # the last 2 s before the stop: past the speed-up
    top = float(speed[drive - settle : drive].mean())
    accel = float(plan_dynamics(straight[None, : drive + 1], dt)["accel"][0])
    # From the last step at top speed on: the first difference is the stop command's.
    stopping = straight[None, drive - 1 :]
    braking = float(plan_dynamics(stopping, dt, start_at_rest=False)["decel"][0])
    # Acceleration into step j (j = 0: from rest), over the steps still under 90 % of top.
    into = np.concatenate([[speed[0] / dt], np.diff(speed[:drive]) / dt])
    sustained = float(np.median(into[speed[:drive] < 0.9 * top]))
    moving = np.hypot(states[0, :, 3], states[0, :, 4])  # instantaneous, at each row
    reached = int(np.argmax(moving >= 0.9 * top))
    stopped = drive + int(np.argmax(moving[drive:] < 0.01))

    turns = []
    for i, throttle in enumerate(throttles, start=1):
        path = xy[i, -window - 1 :]
        step = np.diff(path, axis=0)
        heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
        seconds = window * dt
        v = float(np.linalg.norm(step, axis=-1).sum() / seconds)
        rate = float(abs(heading[-1] - heading[0]) / ((window - 1) * dt))
        peak = plan_dynamics(path[None], dt, start_at_rest=False)["lateral"][0]
        radius = v / rate if rate > 0 else np.inf
        turns.append(TurnRun(float(throttle), v, radius, v * rate, float(peak), float(tilt[i])))
    # Lateral: the largest steady v^2/R over the sweep. It has grown with every throttle up
    # to full (no slide caps it; the car understeers instead), where the turn's speed
    # saturates; the benchmark prints the sweep.
    lateral = max(t.lateral for t in turns)
    return CarMeasurement(
        limits=CarLimits(top_speed=top, accel_from_rest=accel, braking=braking, lateral=lateral),
        control_period=dt,
        sustained_accel=sustained,
        time_to_90=reached * dt,
        stop_distance=float(np.linalg.norm(straight[stopped] - straight[drive])),
        turns=tuple(turns),
    )


def measure_car_limits(sim: SimConfig | None = None, **kwargs) -> CarLimits:
    """The car's limits measured in MuJoCo at `sim`'s timing (see `measure_car`)."""
    return measure_car(sim, **kwargs).limits
