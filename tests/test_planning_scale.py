"""benchmarks.performance.planning_scale: its teams are valid scenarios of every size, and
its line fit by hand."""

import numpy as np
import pytest

from benchmarks.common import grid_team
from benchmarks.performance import planning_scale
from mrdiff.maze import load_maze


@pytest.mark.parametrize("n", [2, 4, 8, 16, 32])
def test_each_team_is_n_robots_1_m_apart_in_free_space(n):
    team = grid_team(n, planning_scale.SPACING)
    team.validate(load_maze("paper"))  # raises on a start or goal too close to a wall
    places = np.asarray(team.offsets)
    assert team.n_robots == n
    gaps = np.linalg.norm(places[:, None] - places[None], axis=-1) + np.eye(n) * 9
    assert gaps.min() == pytest.approx(1.0)
    np.testing.assert_allclose(places.mean(axis=0), 0.0, atol=1e-12)


def test_the_line_fit_by_hand():
    # t = 1 + 0.5 N exactly: slope, intercept and R^2 = 1.
    fit = planning_scale.fit([2, 4, 8], [2.0, 3.0, 5.0])
    assert fit == pytest.approx({"intercept": 1.0, "slope": 0.5, "r2": 1.0})
    # The same line plus residuals (0.2, -0.3, 0.1), which sum to 0 and are orthogonal to N
    # (0.4 - 1.2 + 0.8): the fit is unchanged and R^2 = 1 - var(residuals) / var(t).
    noisy = planning_scale.fit([2, 4, 8], [2.2, 2.7, 5.1])
    assert noisy["slope"] == pytest.approx(0.5) and noisy["intercept"] == pytest.approx(1.0)
    assert noisy["r2"] == pytest.approx(1 - (0.04 + 0.09 + 0.01) / 3 / np.var([2.2, 2.7, 5.1]))
