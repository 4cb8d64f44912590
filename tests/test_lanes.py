"""Lanes: the keep-right shift of a path, checked against hand-computed geometry."""

import numpy as np
import pytest

from mrdiff.coordination.lanes import keep_right
from mrdiff.coordination.per_robot import ModelPlannerConfig
from mrdiff.maze import Maze

OPEN = Maze.from_yaml_text("name: open\narena: [-10, -10, 10, 10]\nwalls: []\n")
# A wall whose face is at y = -0.6: 0.6 m to the right of a robot driving +x along y = 0.
WALLED = Maze.from_yaml_text(
    "name: walled\narena: [-10, -10, 10, 10]\nwalls:\n  - [-2, -3, 2, -0.6]\n"
)


def straight(x0=-6.0, x1=6.0, n=121):
    """A path along +x on y = 0, 0.1 m a step."""
    return np.stack([np.linspace(x0, x1, n), np.zeros(n)], axis=1)


def test_a_straight_path_in_the_open_moves_the_offset_to_its_right_and_keeps_its_ends():
    path = straight()
    shifted = keep_right(path, OPEN, 0.5, clearance=0.33, ramp=1.0)
    np.testing.assert_array_equal(shifted[[0, -1]], path[[0, -1]])
    np.testing.assert_allclose(shifted[:, 0], path[:, 0], atol=1e-12)  # only sideways
    # Driving +x, the right is -y; beyond the 1 m ramp (10 steps) and the smoothing windows
    # the full 0.5 m.
    np.testing.assert_allclose(shifted[20:-20, 1], -0.5, atol=1e-9)
    # Within the ramp the shift grows with the distance from the end: 0.3 m out, 0.15 m.
    assert shifted[3, 1] == pytest.approx(-0.15, abs=1e-9)
    assert (np.diff(shifted[:11, 1]) <= 1e-12).all()
    # Driving the other way the shift is to +y: opposing streams 1 m apart.
    back = keep_right(path[::-1], OPEN, 0.5, clearance=0.33)
    assert back[60, 1] == pytest.approx(0.5) and back[60, 1] - shifted[60, 1] == pytest.approx(1.0)


def test_a_wall_on_the_right_limits_the_shift_to_the_clearance():
    shifted = keep_right(straight(), WALLED, 0.5, clearance=0.33)
    # Beside the wall (x in [-2, 2]) the largest of the levels 0, 1/16, ... 1/2 m that keeps
    # 0.33 m from the face at -0.6: 0.25 m (0.3125 would leave 0.2875).
    beside = np.abs(shifted[:, 0]) < 1.0
    np.testing.assert_allclose(shifted[beside, 1], -0.25, atol=1e-9)
    assert WALLED.sdf(shifted).min() >= 0.33 - 1e-9
    # Away from it the full shift again.
    assert shifted[20, 1] == pytest.approx(-0.5)


def test_no_offset_or_a_path_at_rest_is_left_as_it_is():
    path = straight()
    np.testing.assert_array_equal(keep_right(path, OPEN, 0.0, clearance=0.33), path)
    rest = np.zeros((20, 2))
    np.testing.assert_array_equal(keep_right(rest, OPEN, 0.5, clearance=0.33), rest)


def test_a_negative_lane_offset_is_refused_with_the_value():
    with pytest.raises(ValueError, match="lane_offset must be >= 0, got -0.1"):
        ModelPlannerConfig(lane_offset=-0.1)
