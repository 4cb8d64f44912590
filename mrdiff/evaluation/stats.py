"""Paired confidence measures for a method against the baseline over the same repeats.

Every method of a repeat starts from the same noise (`mrdiff.planning`), so repeat r of
`guided` and repeat r of `baseline` form a pair, and the noise shared by the pair cancels in
their difference d_r. Two measures of whether mean(d) is outside the noise:
- a percentile bootstrap interval of mean(d), the pairs resampled with replacement;
- the two-sided Wilcoxon signed-rank test of "d is symmetric about 0", exact (every sign
  assignment enumerated) up to 20 non-zero pairs, the normal approximation beyond.
"""

from __future__ import annotations

import itertools
import math
from statistics import NormalDist

import numpy as np

__all__ = ["bootstrap_interval", "signed_rank_p", "paired_comparison", "wilson_interval"]

EXACT_LIMIT = 20
"""Largest number of non-zero differences whose 2^n sign assignments are enumerated."""


def _differences(baseline, other) -> np.ndarray:
    baseline, other = np.asarray(baseline, dtype=float), np.asarray(other, dtype=float)
    if baseline.shape != other.shape or baseline.ndim != 1 or len(baseline) < 2:
        raise ValueError(
            f"a paired comparison needs two 1-D arrays of the same length >= 2, got shapes "
            f"{baseline.shape} and {other.shape}"
        )
    if not (np.isfinite(baseline).all() and np.isfinite(other).all()):
        raise ValueError("a paired comparison needs finite values")
    return other - baseline


def bootstrap_interval(
    differences, *, confidence: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of paired differences."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    d = np.asarray(differences, dtype=float)
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(means, [tail, 100 - tail])
    return float(low), float(high)


def _ranks(values: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties sharing their average rank."""
    order = np.argsort(values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    for value in np.unique(values):
        tied = values == value
        ranks[tied] = ranks[tied].mean()
    return ranks


def signed_rank_p(differences) -> float:
    """Two-sided p-value of the Wilcoxon signed-rank test (zero differences dropped).

    W+ is the sum of the ranks of |d| over the positive d; under the null every sign is
    equally likely, so p = P(|W+ - E W+| >= |w - E W+|) over the 2^n sign assignments."""
    d = np.asarray(differences, dtype=float)
    d = d[d != 0]
    n = len(d)
    if n == 0:
        return 1.0
    ranks = _ranks(np.abs(d))
    observed = ranks[d > 0].sum()
    centre = ranks.sum() / 2
    if n <= EXACT_LIMIT:
        signs = np.array(list(itertools.product((0.0, 1.0), repeat=n)))
        null = signs @ ranks
        # The tolerance keeps ties of W+ (half-ranks) on the extreme side.
        extreme = np.abs(null - centre) >= abs(observed - centre) - 1e-9
        return float(extreme.mean())
    spread = np.sqrt((ranks**2).sum() / 4)
    z = abs(observed - centre) / spread
    return math.erfc(z / math.sqrt(2))


def paired_comparison(
    baseline, other, *, confidence: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> dict[str, float]:
    """Mean and std of other - baseline over the pairs, its bootstrap interval and the
    signed-rank p-value; `outside_noise` is 1.0 when the interval excludes 0."""
    d = _differences(baseline, other)
    low, high = bootstrap_interval(d, confidence=confidence, resamples=resamples, seed=seed)
    return {
        "delta_mean": float(d.mean()),
        "delta_std": float(d.std(ddof=1)),
        "ci_low": low,
        "ci_high": high,
        "p_signed_rank": signed_rank_p(d),
        "outside_noise": float(high < 0 or low > 0),
        "pairs": float(len(d)),
    }


def wilson_interval(
    successes: int, trials: int, *, confidence: float = 0.95
) -> tuple[float, float]:
    """Wilson score interval of a success rate k / n (in [0, 1]); unlike the normal
    interval it stays inside [0, 1] and is not empty at k = 0 or k = n."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes}/{trials}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    rate, z2 = successes / trials, z * z / trials
    centre = (rate + z2 / 2) / (1 + z2)
    half = z / (1 + z2) * math.sqrt(rate * (1 - rate) / trials + z2 / (4 * trials))
    # At k = 0 (k = n) the bound is exactly 0 (1); the formula gives it up to rounding.
    low = 0.0 if successes == 0 else centre - half
    high = 1.0 if successes == trials else centre + half
    return low, high
