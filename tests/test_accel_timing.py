"""Acceleration-limited re-timing: within the car's limits, apart from earlier robots, and the
lattice search against hand cases."""

import numpy as np
import pytest

from mrdiff.coordination.accel_timing import accel_timing_index, turn_speed_cap
from mrdiff.coordination.retiming import RetimingConfig, retime, retime_robots
from mrdiff.evaluation.metrics import pair_step_distances
from mrdiff.sim.limits import CarLimits, check_dynamics

H = 176
DT = RetimingConfig().control_period
ACCEL = RetimingConfig(kind="accel")


def hurried(start, goal, share=0.25):
    """A straight plan that covers start -> goal in the first `share` of the horizon, far
    faster than the car accelerates (its own timing asks 20 m/s^2 and more)."""
    fraction = np.clip(np.linspace(0, 1, H) / share, 0, 1)
    return np.asarray(start, float) + fraction[:, None] * (np.subtract(goal, start))


def test_a_hurried_plan_becomes_one_the_car_can_drive_from_rest_to_rest():
    plan = hurried([0, 0], [20, 0])[None]
    assert not check_dynamics(plan, DT)["within_limits"][0]
    timed, failed = retime(plan, ACCEL)
    dynamics = check_dynamics(timed, DT, end_at_rest=True, tolerance=0.0)
    assert failed == 0 and dynamics["within_limits"][0]
    # It keeps to the 0.9 share of the braking limit it plans to, and reaches its goal.
    assert dynamics["accel"][0] <= 0.9 * CarLimits().braking + 1e-9
    assert dynamics["speed"][0] <= CarLimits().top_speed
    np.testing.assert_allclose(timed[0, -1], [20, 0])
    np.testing.assert_allclose(timed[0, 0], [0, 0])
    # On its own path: every state is on the segment.
    np.testing.assert_allclose(timed[0, :, 1], 0.0)
    assert (np.diff(timed[0, :, 0]) >= -1e-12).all()


def test_a_later_robot_waits_for_the_one_that_crosses_its_path():
    first = hurried([10, -10], [10, 10])  # crosses y = 0 at x = 10
    second = hurried([0, 0], [20, 0])
    timed, failed = retime_robots(np.stack([first, second]), ACCEL)
    assert failed == []
    _, distances = pair_step_distances(timed)
    assert distances.min() >= ACCEL.separation
    assert check_dynamics(timed, DT, end_at_rest=True)["within_limits"].all()


def test_a_trip_longer_than_the_horizon_allows_is_left_unresolved():
    # 176 states of 0.14 s are 24.5 s: at 2.9 m/s at most 71 m; 90 m cannot be driven.
    plan = hurried([0, 0], [90, 0], share=1.0)[None]
    timed, failed = retime_robots(plan, ACCEL)
    assert failed == [0]
    np.testing.assert_array_equal(timed, plan)  # it keeps its planned timing


def test_the_lattice_search_takes_the_cheapest_path_of_bounded_speed_changes():
    # Four points, five states: from rest at 0, speed changes by one quantum a period.
    # Lag costs favour being at point 1 at t = 1, but a first step of 1 then 2 quanta would
    # end at 3 by t = 2; the cheapest that arrives at rest (last step <= 1) is 0,1,2,3,3.
    lag = np.array(
        [
            [0, 9, 9, 9],
            [9, 0, 9, 9],
            [9, 9, 0, 9],
            [9, 9, 9, 0],
            [9, 9, 9, 0],
        ],
        dtype=float,
    )
    index = accel_timing_index(lag, np.full(4, 3), stop_at_goal=True)
    np.testing.assert_array_equal(index, [0, 1, 2, 3, 3])
    # A blocked point (inf) at t = 2 forces a wait: 0, 1, 1, 2, 3.
    blocked = lag.copy()
    blocked[2, 2] = np.inf
    blocked[2, 3] = np.inf
    assert list(accel_timing_index(blocked, np.full(4, 3), stop_at_goal=True)) == [0, 1, 1, 2, 3]
    # A speed cap of 0 at point 2 makes it impassable: no timing.
    cap = np.array([3, 3, 0, 3])
    assert accel_timing_index(lag, cap, stop_at_goal=True) is None


def test_the_turn_cap_slows_the_car_at_a_corner_only():
    # An L: 10 m east, then 10 m north. 2 v q sin(theta / 2) <= a_lat dt^2 with theta = 90
    # degrees at the corner: v <= a_lat dt^2 / (2 q sin 45).
    path = np.concatenate(
        [
            np.c_[np.linspace(0, 10, 50), np.zeros(50)],
            np.c_[np.full(50, 10), np.linspace(0, 10, 50)],
        ]
    )
    arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    quantum, lateral = 0.04, 5.3 * DT**2
    s = np.array([2.0, 10.0, 18.0])
    cap = turn_speed_cap(path, arc, s, quantum, 10, lateral)
    assert cap[0] == cap[2] == 10
    assert cap[1] == int(lateral / (2 * quantum * np.sin(np.pi / 4)))


def test_the_accel_settings_are_checked():
    with pytest.raises(ValueError, match=r"limit_share must be in \(0, 1\], got 0"):
        RetimingConfig(kind="accel", limit_share=0)
    with pytest.raises(ValueError, match="kind must be one of"):
        RetimingConfig(kind="fast")
