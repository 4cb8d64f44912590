"""The car's measured limits and the per-plan dynamics check against them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mrdiff.sim.batch import BatchSim
from mrdiff.sim.car import SimConfig, car_geometry
from mrdiff.sim.limits import (
    CarLimits,
    measure_car,
    measure_car_limits,
    plan_dynamics,
    within_limits,
)
from mrdiff.sim.worlds import open_world

DT = SimConfig().control_period  # 0.14 s
SIM = SimConfig(nthread=1)


def _line(distances: np.ndarray, direction=(1.0, 0.0)) -> np.ndarray:
    """One plan [1, H, 2] along `direction` at the given distances from the origin."""
    unit = np.asarray(direction) / np.linalg.norm(direction)
    return (np.asarray(distances, dtype=float)[:, None] * unit)[None]


def _uniform(accel: float, steps: int, v_start: float = 0.0) -> np.ndarray:
    """Distances at t = k dt of a uniform acceleration (negative: braking) from v_start."""
    t = np.arange(steps + 1) * DT
    return v_start * t + accel * t**2 / 2


def _circle(radius: float, step_angle: float, steps: int) -> np.ndarray:
    angle = step_angle * np.arange(steps + 1)
    return (radius * np.stack([np.cos(angle), np.sin(angle)], -1))[None]


# --- plan_dynamics against hand computations --------------------------------------------


def test_straight_constant_speed():
    d = 0.2  # m a step: 0.2 / 0.14 = 1.4286 m/s
    plan = _line(d * np.arange(30), direction=(3.0, -4.0))
    dyn = plan_dynamics(plan, DT, start_at_rest=False)
    assert dyn["speed"][0] == pytest.approx(d / DT)
    assert dyn["accel"][0] == pytest.approx(0.0, abs=1e-9)
    assert dyn["decel"][0] == pytest.approx(0.0, abs=1e-9)
    assert dyn["lateral"][0] == pytest.approx(0.0, abs=1e-7)
    # From rest, the first step is a speed change from 0 over one period: (d / dt) / dt.
    started = plan_dynamics(plan, DT)
    assert started["accel"][0] == pytest.approx(d / DT**2)
    assert started["decel"][0] == pytest.approx(0.0, abs=1e-9)
    # A stop after the last row is the same change the other way.
    stopped = plan_dynamics(plan, DT, start_at_rest=False, end_at_rest=True)
    assert stopped["decel"][0] == pytest.approx(d / DT**2)
    assert stopped["accel"][0] == pytest.approx(0.0, abs=1e-9)


def test_uniform_acceleration_and_braking():
    a = 1.7
    speeding = plan_dynamics(_line(_uniform(a, 20)), DT)
    # Step k's mean speed is a dt (k + 1/2): consecutive steps differ by a dt, the first
    # step (a dt / 2 from rest) by a dt / 2.
    assert speeding["accel"][0] == pytest.approx(a)
    assert speeding["speed"][0] == pytest.approx(a * DT * 19.5)
    assert speeding["decel"][0] == pytest.approx(0.0, abs=1e-9)
    assert speeding["lateral"][0] == pytest.approx(0.0, abs=1e-7)
    # Braking uniformly from 2.5 m/s for 10 steps (to 0.12 m/s), diagonally.
    braking = _line(_uniform(-a, 10, v_start=2.5), direction=(1.0, 1.0))
    dyn = plan_dynamics(braking, DT, start_at_rest=False)
    assert dyn["decel"][0] == pytest.approx(a)
    assert dyn["accel"][0] == pytest.approx(0.0, abs=1e-9)
    assert dyn["speed"][0] == pytest.approx(2.5 - a * DT / 2)


def test_circle_at_constant_speed_is_v_squared_over_r():
    for radius, speed in [(1.5, 2.0), (0.8, 0.6), (5.0, 2.9)]:
        step_angle = speed * DT / radius
        dyn = plan_dynamics(_circle(radius, step_angle, 60), DT, start_at_rest=False)
        # Chords are a little shorter than arcs: both figures within (omega dt)^2 / 12.
        error = step_angle**2 / 12 + 1e-9
        assert dyn["speed"][0] == pytest.approx(speed, rel=error)
        assert dyn["lateral"][0] == pytest.approx(speed**2 / radius, rel=2 * error)
        assert dyn["accel"][0] == pytest.approx(0.0, abs=1e-9)
        assert dyn["decel"][0] == pytest.approx(0.0, abs=1e-9)
    # Clockwise is the same.
    dyn = plan_dynamics(_circle(1.5, -2.0 * DT / 1.5, 60), DT, start_at_rest=False)
    assert dyn["lateral"][0] == pytest.approx(2.0**2 / 1.5, rel=0.01)


def test_the_split_is_the_second_difference():
    # Three rows: one acceleration, whose two parts make up the second difference.
    rng = np.random.default_rng(0)
    plans = np.cumsum(rng.normal(0, 0.2, (200, 3, 2)), axis=1)
    dyn = plan_dynamics(plans, DT, start_at_rest=False)
    along = dyn["accel"] - dyn["decel"]
    assert np.all((dyn["accel"] == 0) | (dyn["decel"] == 0))
    second = np.linalg.norm(plans[:, 2] - 2 * plans[:, 1] + plans[:, 0], axis=-1) / DT**2
    np.testing.assert_allclose(np.hypot(along, dyn["lateral"]), second, rtol=1e-9)
    # The longitudinal part has the sign of the change of step length.
    steps = np.linalg.norm(np.diff(plans, axis=1), axis=-1)
    assert np.all(np.sign(along) == np.sign(steps[:, 1] - steps[:, 0]))


def test_reversal_and_steps_without_heading():
    d = 0.2
    # Forward then straight back: no change of speed, the whole change across (2 v / dt).
    back = np.array([[[0.0, 0.0], [d, 0.0], [0.0, 0.0]]])
    dyn = plan_dynamics(back, DT, start_at_rest=False)
    assert dyn["lateral"][0] == pytest.approx(2 * d / DT**2)
    assert dyn["accel"][0] == pytest.approx(0.0, abs=1e-9)
    # Along x, a held row (a zero step), 0.5 mm back, then along y: the short steps have no
    # heading, so the turn is a stop and a start, with no lateral acceleration.
    tiny = 5e-4
    held = np.array([[[0, 0], [d, 0], [d, 0], [d - tiny, 0], [d - tiny, d]]], dtype=float)
    dyn = plan_dynamics(held, DT, start_at_rest=False)
    assert dyn["lateral"][0] == 0.0
    assert dyn["decel"][0] == pytest.approx(d / DT**2)
    assert dyn["accel"][0] == pytest.approx((d - tiny) / DT**2)
    # Under a 0.1 mm threshold the 0.5 mm step has a heading, and the turn from it into +y
    # (90 degrees) is lateral: (v + v') sin(45 deg) / dt.
    finer = plan_dynamics(held, DT, start_at_rest=False, min_step=1e-4)
    assert finer["lateral"][0] == pytest.approx((d + tiny) / DT**2 * math.sqrt(0.5))


def test_shapes_and_degenerate_plans():
    plans = np.zeros((4, 10, 2))
    dyn = plan_dynamics(plans, DT)
    assert set(dyn) == {"speed", "accel", "decel", "lateral"}
    for value in dyn.values():
        assert value.shape == (4,)
        np.testing.assert_array_equal(value, 0.0)
    single = plan_dynamics(np.zeros((3, 1, 2)), DT)
    assert all(v.shape == (3,) and np.all(v == 0) for v in single.values())
    one_step = plan_dynamics(np.array([[[0.0, 0.0], [0.1, 0.0]]]), DT)
    assert one_step["accel"][0] == pytest.approx(0.1 / DT**2)
    assert one_step["lateral"][0] == 0.0
    # Plans are independent rows of the batch.
    batch = np.concatenate([_line(0.1 * np.arange(8)), _line(_uniform(1.0, 7))])
    dyn = plan_dynamics(batch, DT)
    for i in range(2):
        alone = plan_dynamics(batch[i : i + 1], DT)
        assert all(dyn[k][i] == alone[k][0] for k in dyn)
    with pytest.raises(ValueError, match="B, H >= 1, 2"):
        plan_dynamics(np.zeros((10, 2)), DT)
    with pytest.raises(ValueError, match="B, H >= 1, 2"):
        plan_dynamics(np.zeros((1, 10, 3)), DT)
    with pytest.raises(ValueError, match="control_period"):
        plan_dynamics(plans, 0.0)


# --- within_limits ----------------------------------------------------------------------

LIMITS = CarLimits(top_speed=2.0, accel_from_rest=1.5, braking=1.8, lateral=4.0)
TOL = 0.05
FREE = CarLimits(top_speed=1e3, accel_from_rest=1e3, braking=1e3, lateral=1e3)


def test_within_limits_speed():
    edge = LIMITS.top_speed * (1 + TOL)
    plans = np.concatenate([_line(s * DT * np.arange(20)) for s in (0.99 * edge, 1.01 * edge)])
    ok = within_limits(plans, DT, LIMITS, TOL, start_at_rest=False)
    np.testing.assert_array_equal(ok, [True, False])
    assert ok.dtype == bool
    # Tolerance 0: the limit itself is the edge.
    plans = np.concatenate([_line(s * DT * np.arange(20)) for s in (1.99, 2.01)])
    np.testing.assert_array_equal(
        within_limits(plans, DT, LIMITS, 0.0, start_at_rest=False), [True, False]
    )


def test_within_limits_acceleration_and_braking():
    edge = LIMITS.accel_from_rest * (1 + TOL)
    # Uniformly from rest for 8 steps: under 2 m/s at 1.6 m/s^2.
    plans = np.concatenate([_line(_uniform(a, 8)) for a in (0.99 * edge, 1.01 * edge)])
    np.testing.assert_array_equal(within_limits(plans, DT, LIMITS, TOL), [True, False])
    edge = LIMITS.braking * (1 + TOL)
    plans = np.concatenate(
        [_line(_uniform(-a, 6, v_start=1.9)) for a in (0.99 * edge, 1.01 * edge)]
    )
    np.testing.assert_array_equal(
        within_limits(plans, DT, LIMITS, TOL, start_at_rest=False), [True, False]
    )
    # A plan that jumps off from rest fails only when the start counts as one from rest.
    cruise = _line(1.5 * DT * np.arange(12))
    assert within_limits(cruise, DT, LIMITS, TOL, start_at_rest=False)[0]
    assert not within_limits(cruise, DT, LIMITS, TOL)[0]
    # And one arriving at speed fails when it has to stop at its last row.
    assert not within_limits(cruise, DT, LIMITS, TOL, start_at_rest=False, end_at_rest=True)[0]


def test_within_limits_lateral():
    edge, radius = LIMITS.lateral * (1 + TOL), 0.8
    plans = []
    for target in (0.99 * edge, 1.01 * edge):
        # The discrete lateral acceleration of a circle is 4 R sin^2(phi / 2) / dt^2 for a
        # step angle phi: choose phi to hit the target exactly (speed sqrt(target R) < 1.9).
        phi = 2 * math.asin(DT * math.sqrt(target / (4 * radius)))
        plans.append(_circle(radius, phi, 40))
    ok = within_limits(np.concatenate(plans), DT, LIMITS, TOL, start_at_rest=False)
    np.testing.assert_array_equal(ok, [True, False])


def test_within_limits_refuses_nan_and_negative_tolerance():
    plans = np.concatenate([_line(0.1 * np.arange(10))] * 2)
    plans[1, 4, 0] = np.nan
    np.testing.assert_array_equal(within_limits(plans, DT, FREE), [True, False])
    with pytest.raises(ValueError, match="tolerance"):
        within_limits(plans, DT, FREE, tolerance=-0.1)


def test_the_cars_own_run_is_within_its_limits():
    """Full throttle from reset, then a stop, sampled at the control period: the default
    limits pass it, and 10 % less on any one of them does not."""
    batch = BatchSim(open_world(1, SIM), 1, 1, SIM)
    batch.reset(np.array([0]), np.zeros((1, 1, 3)))
    rows = [batch.states()[0, 0, :2].copy()]
    for k in range(60):
        batch.step(np.array([[[1.0 if k < 35 else 0.0, 0.0]]]))
        rows.append(batch.states()[0, 0, :2].copy())
    plan = np.array(rows)[None]
    assert within_limits(plan, DT)[0]
    measured = plan_dynamics(plan, DT)
    for name, key in [("top_speed", "speed"), ("accel_from_rest", "accel"), ("braking", "decel")]:
        tight = dataclasses.replace(CarLimits(), **{name: measured[key][0] * 0.9})
        assert not within_limits(plan, DT, tight)[0], name


# --- CarLimits --------------------------------------------------------------------------


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(CarLimits)])
@pytest.mark.parametrize("value", [0.0, -1.5, float("nan")])
def test_car_limits_errors_name_the_field(name, value):
    with pytest.raises(ValueError, match=rf"CarLimits\.{name} must be positive, got {value}"):
        CarLimits(**{name: value})


def test_car_limits_defaults_are_positive_and_frozen():
    limits = CarLimits()
    assert all(getattr(limits, f.name) > 0 for f in dataclasses.fields(limits))
    with pytest.raises(dataclasses.FrozenInstanceError):
        limits.top_speed = 3.0  # type: ignore[misc]


# --- measurement ------------------------------------------------------------------------


def test_measured_limits_agree_with_the_defaults():
    measured, default = measure_car_limits(SIM), CarLimits()
    rim = car_geometry().top_speed
    assert measured.top_speed == pytest.approx(rim, rel=0.05)
    assert measured.top_speed == pytest.approx(default.top_speed, rel=0.05)
    assert 0.5 * default.accel_from_rest < measured.accel_from_rest < 2 * default.accel_from_rest
    # The defaults are the measured figures rounded down to 2 significant figures.
    for f in dataclasses.fields(CarLimits):
        value, rounded = getattr(measured, f.name), getattr(default, f.name)
        assert rounded <= value < rounded + 0.1, f.name


def test_measurement_details():
    m = measure_car(SIM)
    # Accelerating and braking share the wheel servos' torque cap; the start's peak is a
    # little above the sustained figure, and both near the 2.1 m/s^2 measured before.
    assert m.limits.braking == pytest.approx(m.sustained_accel, rel=0.02)
    assert m.sustained_accel <= m.limits.accel_from_rest < 1.15 * m.sustained_accel
    assert m.sustained_accel == pytest.approx(2.1, abs=0.1)
    # v^2 = 2 b s from top speed, about; 90 % of top speed after 0.9 v / a, about.
    top = m.limits.top_speed
    assert m.stop_distance == pytest.approx(top**2 / (2 * m.limits.braking), rel=0.1)
    assert m.time_to_90 == pytest.approx(0.9 * top / m.sustained_accel, abs=2 * DT)
    # Full steer: the car understeers (radius grows with speed, from about the kinematic
    # one), v^2 / R grows with speed up to full throttle, and the car stays on its wheels.
    turns = m.turns
    assert [t.throttle for t in turns] == sorted(t.throttle for t in turns)
    radii, lateral = [t.radius for t in turns], [t.lateral for t in turns]
    assert np.all(np.diff(radii) > 0) and np.all(np.diff(lateral) > 0)
    geometry = car_geometry()
    kinematic = math.hypot(geometry.wheelbase / math.tan(geometry.max_steer), 0.15)
    assert radii[0] == pytest.approx(kinematic, rel=0.15)
    assert m.limits.lateral == max(lateral)
    assert all(t.peak_lateral >= t.lateral * 0.99 for t in turns)
    assert all(t.speed**2 / t.radius == pytest.approx(t.lateral) for t in turns)
    assert max(t.max_tilt for t in turns) < 0.3
    with pytest.raises(ValueError, match="window_seconds"):
        measure_car(SIM, window_seconds=20.0)
