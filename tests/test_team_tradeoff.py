"""benchmarks.studies.team_tradeoff: the relative drop and the best drop within a wall bound,
by hand."""

import pandas as pd
import pytest

from benchmarks.studies import team_tradeoff


def test_relative_drop_and_the_best_within_the_bound():
    summary = pd.DataFrame(
        {
            "scenario": ["a", "a", "a", "b", "b"],
            "guidance_scale": [0.0, 0.01, 0.1, 0.0, 0.01],
            "r_agent_mean": [60.0, 30.0, 6.0, 50.0, 45.0],
            "r_agent_delta": [0.0, -30.0, -54.0, 0.0, -5.0],
            "r_obs_delta": [0.0, 1.0, 8.0, 0.0, 4.0],
        }
    )
    table = team_tradeoff.tradeoff(summary, [0.01, 0.1])
    assert list(table.relative_drop) == pytest.approx([0.5, 0.9, 0.1])
    # Within +3 R_obs: a keeps lambda 0.01's half; b's only lambda costs 4 points.
    assert team_tradeoff.best_within(table, 3.0) == {"a": 0.5, "b": 0.0}
    assert team_tradeoff.best_within(table, 10.0) == pytest.approx({"a": 0.9, "b": 0.1})
