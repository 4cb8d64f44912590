"""benchmarks.studies.model_time_pairs: the close pairs and their vertex cover, by hand."""

import numpy as np

from benchmarks.studies import model_time_pairs


def test_close_pairs_count_along_the_steps_and_the_cover_touches_each():
    # Robot 0 crosses robots 1 and 2 (on its line, at x = 2 and x = 4); 3 stays far off.
    t = np.linspace(0.0, 6.0, 7)
    paths = np.stack([
        np.stack([t, np.zeros(7)], axis=1),
        np.full((7, 2), [2.0, 0.3]),
        np.full((7, 2), [4.0, -0.3]),
        np.full((7, 2), [0.0, 9.0]),
    ])  # fmt: skip
    pairs = model_time_pairs.close_pairs(paths, 0.508)
    np.testing.assert_array_equal(pairs, [[0, 1], [0, 2]])
    assert model_time_pairs.close_pairs(paths, 0.2).size == 0  # 0.3 m is the closest
    # Robot 0 is in both pairs: it alone covers them.
    assert model_time_pairs.vertex_cover(pairs, 4) == [0]
    # Two disjoint pairs need one robot each, the lower index among equals.
    assert model_time_pairs.vertex_cover(np.array([[1, 2], [0, 3]]), 4) == [0, 1]
    assert model_time_pairs.vertex_cover(np.empty((0, 2)), 4) == []


def test_the_spread_of_draws_is_the_largest_gap_between_two_draws_at_one_state():
    from benchmarks.studies.draw_spread import draw_spread

    # Robot 0's three draws: on y = 0, on y = 0.1 and, at the last state only, 0.5 m off.
    base = np.stack([np.linspace(0.0, 4.0, 5), np.zeros(5)], axis=1)
    lifted = base + [0.0, 0.1]
    late = base.copy()
    late[-1, 1] = 0.5
    still = np.zeros((5, 2))
    draws = np.stack([np.stack([d, still]) for d in (base, lifted, late)])  # [3, 2, 5, 2]
    np.testing.assert_allclose(draw_spread(draws), [0.5, 0.0])
    np.testing.assert_allclose(draw_spread(draws[:2]), [0.1, 0.0])
    np.testing.assert_allclose(draw_spread(draws[:1]), [0.0, 0.0])
