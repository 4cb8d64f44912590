"""Sampled paths smoothed towards what the car can drive: hooks gone, walls kept, timing kept."""

import numpy as np

from mrdiff.coordination.drivable import smooth_path, smooth_paths
from mrdiff.coordination.retiming import arc_lengths
from mrdiff.maze import Maze

OPEN = Maze.from_yaml_text("name: open\narena: [-10, -10, 10, 10]\nwalls: []\n")
# A wall from the bottom of the arena up to y = 0 between x = -0.5 and 0.5.
WALL = Maze.from_yaml_text(
    "name: wall\narena: [-10, -10, 10, 10]\nwalls:\n  - [-0.5, -10, 0.5, 0]\n"
)


def _shares(path: np.ndarray) -> np.ndarray:
    arc = arc_lengths(path)
    return arc / arc[-1]


def test_a_hook_at_the_start_is_smoothed_away_with_the_ends_and_the_timing_kept():
    # 5 cm back from the start, then 4 m east: a turn the car cannot make on the spot.
    back = np.c_[np.linspace(0.0, -0.05, 6), np.zeros(6)]
    ahead = np.c_[np.linspace(-0.05, 4.0, 60), np.zeros(60)]
    path = np.concatenate([back, ahead[1:]])
    out = smooth_path(path, OPEN, 1.0, clearance=0.33)
    np.testing.assert_array_equal(out[[0, -1]], path[[0, -1]])
    # Every 1 m window of the path gains ground, so its average never turns back.
    assert (np.diff(out[:, 0]) >= -1e-12).all()
    assert np.diff(path[:, 0]).min() < 0
    # Each state keeps its share of the length: the path's own timing.
    np.testing.assert_allclose(_shares(out)[1:-1], _shares(path)[1:-1], atol=0.02)


def test_a_corner_is_rounded_only_as_far_as_the_wall_leaves_room():
    # Up at x = -2, east 0.35 m over the wall's top, down its east side 0.35 m off it. The
    # first corner is far from the wall; the average over 1 m would pull the second towards
    # the wall's corner (0.5, 0): to the window's centroid, about (0.725, 0.225), 0.318 m
    # from it, inside the 0.33 m the blend keeps.
    up = np.c_[np.full(34, -2.0), np.linspace(-3.0, 0.35, 34)]
    over = np.c_[np.linspace(-2.0, 0.85, 29), np.full(29, 0.35)]
    down = np.c_[np.full(34, 0.85), np.linspace(0.35, -3.0, 34)]
    path = np.concatenate([up, over[1:], down[1:]])
    assert WALL.sdf(path).min() >= 0.35 - 1e-9
    out = smooth_path(path, WALL, 1.0, clearance=0.33)
    assert WALL.sdf(out).min() >= 0.33 - 1e-6
    np.testing.assert_array_equal(out[[0, -1]], path[[0, -1]])
    corner = np.argmin(np.linalg.norm(path - [-2.0, 0.35], axis=-1))
    assert np.linalg.norm(out[corner] - path[corner]) > 0.05  # the far corner is cut
    # Without the blend's clearance the average does come that near the wall.
    assert WALL.sdf(smooth_path(path, WALL, 1.0, clearance=0.0)).min() < 0.33


def test_no_window_or_no_motion_leaves_the_paths_unchanged():
    still = np.zeros((10, 2))
    line = np.c_[np.linspace(0, 3, 10), np.zeros(10)]
    paths = np.stack([still, line])
    np.testing.assert_array_equal(smooth_paths(paths, OPEN, 0.0, clearance=0.33), paths)
    np.testing.assert_array_equal(smooth_path(still, OPEN, 1.0, clearance=0.33), still)
    # A straight line is its own average.
    np.testing.assert_allclose(smooth_path(line, OPEN, 1.0, clearance=0.33), line, atol=1e-9)
