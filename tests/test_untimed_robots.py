"""benchmarks.studies.untimed_robots: the fastest drive alone against a hand computation, and
how two paths meet."""

import numpy as np
import pytest

from benchmarks.studies import untimed_robots
from mrdiff.coordination.retiming import RetimingConfig


def _line(length: float, points: int = 201) -> np.ndarray:
    return np.stack([np.linspace(0.0, length, points), np.zeros(points)], axis=-1)


def test_a_straight_trip_takes_the_trapezoid_s_time():
    # 20 m from rest to rest at 2.0 m/s^2 (the lesser of braking and acceleration from rest)
    # and 2.9 m/s top speed: 20 / 2.9 + 2.9 / 2.0 = 8.35 s, or 8.53 s braking at 0.8 of it
    # (the envelope's share), i.e. 59.6-60.9 periods of 0.14 s, the start's state on top.
    config = RetimingConfig(kind="accel")
    states = untimed_robots.fastest_states(_line(20.0), config)
    assert 61 <= states <= 63
    # Twice the trip adds its cruise, 20 / 2.9 s = 49.3 periods.
    longer = untimed_robots.fastest_states(_line(40.0, 401), config)
    assert longer - states == pytest.approx(49.3, abs=1.5)


def test_a_corner_slows_the_drive():
    straight = _line(20.0)
    corner = np.concatenate([_line(10.0, 101), np.stack([np.full(100, 10.0),
                             np.linspace(0.1, 10.0, 100)], axis=-1)])  # fmt: skip
    config = RetimingConfig(kind="accel")
    assert untimed_robots.fastest_states(corner, config) > untimed_robots.fastest_states(
        straight, config
    )


def test_how_two_paths_meet():
    a = _line(10.0)
    assert untimed_robots.meeting_way(a, a + [0.0, 0.5]) == "same way"
    assert untimed_robots.meeting_way(a, a[::-1] + [0.0, 0.5]) == "head-on"
    across = np.stack([np.full(201, 5.0), np.linspace(-5.0, 5.0, 201)], axis=-1)
    assert untimed_robots.meeting_way(a, across) == "across"


def test_a_robot_parked_on_the_other_s_path_at_both_ends():
    a = _line(10.0)
    inside = np.stack([np.linspace(2.0, 8.0, 201), np.full(201, 0.3)], axis=-1)
    assert untimed_robots.places_on_path(a, inside, 0.75)
    assert untimed_robots.places_on_path(inside, a, 0.75)  # either way round
    beside = inside + [0.0, 0.5]  # 0.8 m off a's line
    assert not untimed_robots.places_on_path(a, beside, 0.75)
