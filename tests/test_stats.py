"""Paired confidence measures against hand computations."""

import numpy as np
import pandas as pd
import pytest

from mrdiff.evaluation.plans import summarise
from mrdiff.evaluation.stats import bootstrap_interval, paired_comparison, signed_rank_p


def test_signed_rank_p_matches_the_enumerated_null():
    # All five positive: W+ = 15 is one of the two extreme sums of 32 sign patterns.
    assert signed_rank_p([1, 2, 3, 4, 5]) == pytest.approx(2 / 32)
    # One negative: W+ = 14; |W+ - 7.5| >= 6.5 for W+ in {0, 1, 14, 15}.
    assert signed_rank_p([-1, 2, 3, 4, 5]) == pytest.approx(4 / 32)
    # Ties share rank 2: W+ = 4 against a centre of 3, and every pattern is as extreme.
    assert signed_rank_p([1, 1, -1]) == pytest.approx(1.0)
    # Zeros are dropped: the same as the five non-zero differences.
    assert signed_rank_p([0, 0, -1, -2, -3, -4, -5]) == pytest.approx(2 / 32)
    assert signed_rank_p([0, 0]) == 1.0


def test_signed_rank_p_beyond_the_exact_limit_is_the_normal_approximation():
    d = np.arange(1, 31, dtype=float)  # 30 positive differences, ranks 1..30
    centre, spread = 465 / 2, np.sqrt((np.arange(1, 31) ** 2).sum() / 4)
    from math import erfc, sqrt

    assert signed_rank_p(d) == pytest.approx(erfc((465 - centre) / spread / sqrt(2)))


def test_bootstrap_interval_brackets_the_mean_and_collapses_on_constant_differences():
    assert bootstrap_interval([-2.0] * 10) == pytest.approx((-2.0, -2.0))
    d = np.random.default_rng(3).normal(-5.0, 2.0, size=10)
    low, high = bootstrap_interval(d)
    assert low < d.mean() < high
    # A mean of n = 10 resampled: the 95 % interval is about +-1.96 std / sqrt(10) wide.
    half = 1.96 * d.std() / np.sqrt(10)
    assert (high - low) / 2 == pytest.approx(half, rel=0.25)
    with pytest.raises(ValueError, match="confidence must be in"):
        bootstrap_interval(d, confidence=1.5)


def test_paired_comparison_reports_outside_noise_only_when_the_interval_excludes_zero():
    base = np.array([50.0, 55, 60, 52, 58, 54, 57, 51, 59, 56])
    drop = paired_comparison(base, base - np.linspace(10, 12, 10))
    assert drop["delta_mean"] == pytest.approx(-11.0)
    assert drop["outside_noise"] == 1.0 and drop["ci_high"] < 0
    assert drop["p_signed_rank"] == pytest.approx(2 / 1024)
    noise = paired_comparison(base, base + np.array([1.0, -1, 2, -2, 1, -1, 2, -2, 0.5, -0.5]))
    assert noise["outside_noise"] == 0.0 and noise["ci_low"] < 0 < noise["ci_high"]
    with pytest.raises(ValueError, match="same length >= 2"):
        paired_comparison([1.0, 2.0], [1.0])


def metric_rows(scenario: str, r_agent: dict[str, np.ndarray]) -> pd.DataFrame:
    """metric_table rows of one scenario: R_agent per method and repeat, the rest constant."""
    rows = [
        {"scenario": scenario, "method": method, "repeat": r, "r_agent": value, "r_obs": 1.0}
        for method, values in r_agent.items()
        for r, value in enumerate(values)
    ]
    return pd.DataFrame(rows).assign(
        goal_error_m=0.0,
        min_separation_m=0.3,
        path_length_m=30.0,
        in_wall_pct=0.0,
        plan_seconds=1.0,
    )


def test_summary_carries_the_paired_measures_of_each_method():
    repeats = np.arange(10)
    base = 50 + repeats.astype(float)
    metrics = metric_rows("s", {"baseline": base, "guided": base - 3 - 0.1 * repeats})
    summary = summarise(metrics).set_index("method")
    guided = summary.loc["guided"]
    assert guided.r_agent_delta == pytest.approx(-3.45)
    assert guided.r_agent_ci_low <= -3.45 <= guided.r_agent_ci_high < 0
    assert guided.r_agent_p == pytest.approx(2 / 1024)
    # The baseline has no delta to measure; equal R_obs gives no non-zero pair.
    assert np.isnan(summary.loc["baseline", "r_agent_ci_low"])
    assert guided.r_obs_p == 1.0 and guided.r_obs_ci_low == guided.r_obs_ci_high == 0.0


def test_the_guidance_check_needs_every_method_to_drop_enough_and_outside_the_noise():
    from mrdiff.evaluation.plans import guidance_verdict
    from pipeline.assets.planning import InterferenceCheckConfig

    repeats = np.arange(10)
    base = 60 + 0.5 * np.sin(repeats)
    metrics = metric_rows(
        "paper",
        {
            "baseline": base,
            "guided": base - 20,  # -20 points, every pair
            "guided_clearance": base + np.where(repeats % 2, -12.0, 10.0),  # -1: noise
        },
    )
    summary = summarise(metrics)

    def verdict(config):
        return guidance_verdict(summary, config.methods, config.min_reduction, config.outside_noise)

    passed, meta = verdict(InterferenceCheckConfig(methods=["guided"]))
    assert passed and meta["r_agent_delta"] == {"paper.guided": pytest.approx(-20.0)}
    assert not verdict(InterferenceCheckConfig())[0]  # guided_clearance drops 1 point
    assert verdict(InterferenceCheckConfig(min_reduction=-100, outside_noise=False))[0]
    # Only 1 point below the threshold, but inside the noise: refused while outside_noise.
    lenient = InterferenceCheckConfig(min_reduction=0.5)
    low, high = verdict(lenient)[1]["r_agent_ci95"]["paper.guided_clearance"]
    assert low < 0 < high and not verdict(lenient)[0]
    with pytest.raises(ValueError, match=r"unknown guided methods \['baseline'\]"):
        InterferenceCheckConfig(methods=["baseline"])
