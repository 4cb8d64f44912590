"""The re-timing's searches against plain reference versions written out in loops."""

from __future__ import annotations

import numpy as np
import pytest

from mrdiff.coordination.retiming import (
    RetimingConfig,
    arc_lengths,
    cheapest_timing,
    delay_timing,
    near_steps,
    points_along,
)
from mrdiff.evaluation.metrics import step_distances


def reference_timing(grid, arc, blocked, width):
    """The speed-profile DP cell by cell: the cheapest path, ties to the longest step."""
    horizon, size = blocked.shape
    cost = np.full((horizon, size), np.inf)
    came = np.zeros((horizon, size), dtype=int)
    cost[0, 0] = 0.0 if not blocked[0, 0] else np.inf
    for t in range(1, horizon):
        for m in range(size):
            if blocked[t, m]:
                continue
            best, step = np.inf, 0
            for k in range(width, -1, -1):  # longest step first: it wins a tie
                if m - k >= 0 and cost[t - 1, m - k] < best:
                    best, step = cost[t - 1, m - k], k
            cost[t, m] = best + (grid[m] - arc[t]) ** 2
            came[t, m] = step
    if not np.isfinite(cost[-1, -1]):
        return None
    index = [size - 1]
    for t in range(horizon - 1, 0, -1):
        index.append(index[-1] - came[t, index[-1]])
    return np.array(index[::-1])


@pytest.mark.parametrize("seed", range(12))
def test_the_speed_profile_search_is_the_cell_by_cell_dp(seed):
    rng = np.random.default_rng(seed)
    horizon, size, width = 14, 30, int(rng.integers(1, 5))
    grid = np.sort(rng.uniform(0.0, 3.0, size))
    grid[0] = 0.0
    arc = np.sort(rng.uniform(0.0, grid[-1], horizon))
    # Ties on purpose: equal lags make the tie rule matter.
    arc = np.round(arc, 1)
    grid = np.round(grid, 1)
    blocked = rng.random((horizon, size)) < 0.15
    blocked[0, 0] = blocked[-1, -1] = False
    got = cheapest_timing(grid, arc, blocked, width)
    want = reference_timing(grid, arc, blocked, width)
    if want is None:
        assert got is None
    else:
        np.testing.assert_array_equal(got, want)


def test_the_speed_profile_search_reports_a_blocked_corridor():
    blocked = np.zeros((10, 20), dtype=bool)
    blocked[5, :] = True  # no point of the path is free at t = 5
    assert cheapest_timing(np.arange(20.0), np.arange(10.0), blocked, 3) is None


@pytest.mark.parametrize("seed", range(5))
def test_near_steps_is_the_exact_point_to_segment_check(seed):
    rng = np.random.default_rng(seed)
    fixed = np.cumsum(rng.normal(0.0, 0.3, (3, 25, 2)), axis=1)
    points = rng.uniform(fixed.min() - 1, fixed.max() + 1, (200, 2))
    radius = 0.7
    a, b = fixed[:, :-1], fixed[:, 1:]  # [K, H - 1, 2]
    ab = b - a
    ap = points[:, None, None] - a[None]  # [M, K, H - 1, 2]
    along = np.clip((ap * ab).sum(-1) / (ab**2).sum(-1), 0.0, 1.0)
    distance = np.linalg.norm(ap - along[..., None] * ab, axis=-1)
    want = (distance < radius).any(axis=1).T  # [H - 1, M]
    np.testing.assert_array_equal(near_steps(points, fixed, radius), want)


@pytest.mark.parametrize("seed", range(4))
def test_the_delay_search_takes_the_smallest_delay_that_keeps_apart(seed):
    rng = np.random.default_rng(seed)
    horizon, config = 60, RetimingConfig(kind="delay", separation=0.7)
    path = np.stack([np.linspace(0.0, 8.0, horizon), np.zeros(horizon)], axis=1)
    # Robots crossing the path at random times.
    fixed = []
    for _ in range(3):
        x, t0 = rng.uniform(1.0, 7.0), rng.integers(0, horizon // 2)
        y = np.clip((np.arange(horizon) - t0) * 0.3 - 3.0, -3.0, 3.0)
        fixed.append(np.stack([np.full(horizon, x), y], axis=1))
    fixed = np.array(fixed)
    arc = arc_lengths(path)
    length, want = arc[-1], None
    for delay in range(horizon - 1 - int(np.ceil(length / config.max_step)) + 1):
        fraction = np.clip((np.arange(horizon) - delay) / (horizon - 1 - delay), 0.0, 1.0)
        candidate = points_along(path, arc, fraction * length)
        if step_distances(fixed - candidate).min() >= config.separation:
            want = candidate
            break
    got = delay_timing(path, fixed, config)
    if want is None:
        assert got is None
    else:
        np.testing.assert_array_equal(got, want)
