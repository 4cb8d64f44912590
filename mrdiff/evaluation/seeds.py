"""Results over training seeds: each seed's metric table reduced to one row per method, then
the mean over seeds with its interval.

A seed's row is what one `make run` reports (the repeats' mean of R_agent and R_obs, the
drop against the baseline, the collision-free rate); the spread of those rows over training
seeds is the scale on which two runs' numbers can be compared.
"""

import numpy as np
import pandas as pd
from scipy import stats

from mrdiff.evaluation.plans import summarise
from mrdiff.evaluation.stats import wilson_interval

MEASURES = ("r_agent", "r_obs", "r_agent_delta", "r_obs_delta", "success_pct")
"""Per-seed measures, in percent or points: the rates, their drops against the baseline and
the share of collision-free joint plans."""


def seed_rows(seed: int, metrics: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, method) of one seed's metric table: MEASURES and the plans."""
    summary = summarise(metrics)
    if "success" not in summary:
        raise ValueError("the metric table has no collision_free column; plan it again")
    return pd.DataFrame(
        {
            "seed": int(seed),
            "scenario": summary.scenario,
            "method": summary.method,
            "r_agent": summary.r_agent_mean,
            "r_obs": summary.r_obs_mean,
            "r_agent_delta": summary.r_agent_delta,
            "r_obs_delta": summary.r_obs_delta,
            "success_pct": 100 * summary.success,
            "plans": summary.plans,
        }
    )


def over_seeds(rows: pd.DataFrame, *, confidence: float = 0.95) -> pd.DataFrame:
    """Per (scenario, method) over the seeds of ``rows``: for each of MEASURES its mean, its
    std over seeds (ddof 1) and the Student-t interval of the mean; with one seed the std
    is 0 and the interval the value itself. The collision-free plans of every seed are also
    pooled: `free_plans` of `plans`, with the Wilson interval of that rate in percent."""
    out = []
    for (scenario, method), group in rows.groupby(["scenario", "method"], sort=False):
        n = len(group)
        plans = int(group.plans.sum())
        free = int(round(float((group.success_pct * group.plans).sum()) / 100))
        low, high = wilson_interval(free, plans, confidence=confidence)
        row = {"scenario": scenario, "method": method, "seeds": n, "plans": plans}
        row |= {"free_plans": free, "free_ci_low": 100 * low, "free_ci_high": 100 * high}
        quantile = stats.t.ppf(0.5 + confidence / 2, n - 1) if n > 1 else 0.0
        for name in MEASURES:
            values = group[name].to_numpy(float)
            mean = float(values.mean())
            std = float(values.std(ddof=1)) if n > 1 else 0.0
            half = quantile * std / np.sqrt(n)
            row |= {
                f"{name}_mean": mean,
                f"{name}_std": std,
                f"{name}_ci_low": mean - half,
                f"{name}_ci_high": mean + half,
            }
        out.append(row)
    return pd.DataFrame(out)


def seed_study_markdown(summary: pd.DataFrame, rows: pd.DataFrame) -> str:
    """The mean +- std over seeds per scenario and method, then the per-seed table."""
    lines = [
        "| scenario | method | seeds | R_agent % | R_obs % | drop vs baseline (points) "
        "| collision-free % | collision-free plans, pooled |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.itertuples():
        lines.append(
            f"| {r.scenario} | {r.method} | {r.seeds} "
            f"| {r.r_agent_mean:.1f} +- {r.r_agent_std:.1f} "
            f"| {r.r_obs_mean:.1f} +- {r.r_obs_std:.1f} "
            f"| {r.r_agent_delta_mean:+.1f} +- {r.r_agent_delta_std:.1f} "
            f"[{r.r_agent_delta_ci_low:+.1f}, {r.r_agent_delta_ci_high:+.1f}] "
            f"| {r.success_pct_mean:.0f} +- {r.success_pct_std:.0f} "
            f"| {r.free_plans} of {r.plans} [{r.free_ci_low:.0f}, {r.free_ci_high:.0f}] |"
        )
    lines += [
        "",
        "| seed | scenario | method | R_agent % | R_obs % | drop | collision-free % |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows.sort_values(["scenario", "method", "seed"], kind="stable").itertuples():
        lines.append(
            f"| {r.seed} | {r.scenario} | {r.method} | {r.r_agent:.1f} | {r.r_obs:.1f} "
            f"| {r.r_agent_delta:+.1f} | {r.success_pct:.0f} of {r.plans} |"
        )
    return "\n".join(lines)
