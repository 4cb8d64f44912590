"""Lanes: the keep-right shift of a path, checked against hand-computed geometry."""

import numpy as np
import pytest

from mrdiff.coordination.lanes import in_lane, keep_right, lane_alternatives
from mrdiff.coordination.per_robot import ModelPlannerConfig
from mrdiff.coordination.retiming import RetimingConfig, retime_robots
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


def test_a_negative_lane_is_the_same_shift_to_the_left():
    path = straight()
    left = in_lane(path, OPEN, -0.5, clearance=0.33)
    np.testing.assert_array_equal(left[[0, -1]], path[[0, -1]])
    # Driving +x, the left is +y: the mirror of the right lane, 0.5 m beyond the ramps.
    np.testing.assert_allclose(left[20:-20, 1], 0.5, atol=1e-9)
    np.testing.assert_allclose(left[:, 1], -in_lane(path, OPEN, 0.5, clearance=0.33)[:, 1])
    np.testing.assert_array_equal(in_lane(path, OPEN, 0.0, clearance=0.33), path)


def test_lane_alternatives_keep_the_lanes_that_move_the_path_and_stay_off_the_walls():
    # A wall face at y = -0.6 along the whole path: the right lane shifts 0.25 m (the largest
    # level keeping 0.33 m), the left lane the full 0.5 m, and 0 is the path itself.
    along = Maze.from_yaml_text(
        "name: along\narena: [-10, -10, 10, 10]\nwalls:\n  - [-7, -3, 7, -0.6]\n"
    )
    path = straight()
    (lanes,) = lane_alternatives(path[None], along, (0.5, -0.5, 0.0), clearance=0.33)
    assert lanes.shape == (2, *path.shape)
    np.testing.assert_allclose(lanes[0, 20:-20, 1], -0.25, atol=1e-9)
    np.testing.assert_allclose(lanes[1, 20:-20, 1], 0.5, atol=1e-9)
    # Allowed to come within 0.1 m of the face, the right lane would put the body (0.254 m)
    # in the wall: it is dropped, the left lane kept.
    (lanes,) = lane_alternatives(path[None], along, (0.5, -0.5), clearance=0.1)
    assert lanes.shape == (1, *path.shape)
    np.testing.assert_allclose(lanes[0, 20:-20, 1], 0.5, atol=1e-9)
    (none,) = lane_alternatives(path[None], along, (), clearance=0.33)
    assert none.shape == (0, *path.shape)


def test_a_robot_with_no_timing_on_its_path_takes_a_lane_beside_it():
    # Head-on on one line: B (12 m, timed first: longest first) passes A's start and goal, so
    # no timing of A's own path keeps apart; a lane 1 m to either side does.
    a = np.stack([np.linspace(-5.0, 5.0, 100), np.zeros(100)], axis=1)
    b = np.stack([np.linspace(6.0, -6.0, 100), np.zeros(100)], axis=1)
    config = RetimingConfig(kind="accel", longest_first=True, restarts=0)
    _, failed = retime_robots(np.stack([a, b]), config)
    assert failed == [0]
    lanes = [np.stack([in_lane(a, OPEN, 1.0, clearance=0.33)]), np.empty((0, 100, 2))]
    timed, failed = retime_robots(np.stack([a, b]), config, alternatives=lanes)
    assert failed == []
    np.testing.assert_allclose(timed[1, :, 1], 0.0)  # B kept its own path
    assert np.abs(timed[0, :, 1]).max() == pytest.approx(1.0, abs=1e-6)  # A drove the lane
    np.testing.assert_allclose(timed[0, [0, -1]], a[[0, -1]], atol=1e-9)
    gaps = np.linalg.norm(timed[0] - timed[1], axis=-1)
    assert gaps.min() >= config.separation
    with pytest.raises(ValueError, match=r"one array per robot \(2\), got 1"):
        retime_robots(np.stack([a, b]), config, alternatives=lanes[:1])


def test_a_lane_choice_beyond_two_metres_is_refused_with_the_value():
    with pytest.raises(ValueError, match=r"lane_choices must lie in \[-2, 2\] m, got \(0.5, 2.5\)"):
        ModelPlannerConfig(lane_choices=(0.5, 2.5))
