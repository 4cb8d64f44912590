"""Evaluation of joint plans: the metric_table rows, their summary against the baseline with
paired confidence measures, and the lambda sweep's summary and choice."""

from __future__ import annotations

import numpy as np
import pandas as pd

from mrdiff.evaluation.collisions import joint_conflicts
from mrdiff.evaluation.metrics import interference, step_ratios
from mrdiff.evaluation.stats import paired_comparison, wilson_interval
from mrdiff.evaluation.success import FAILURE_REASONS, joint_success
from mrdiff.maze import load_maze

__all__ = [
    "joint_positions",
    "evaluate_plans",
    "summarise",
    "success_rates",
    "paired_deltas",
    "sweep_summary",
    "choose_guidance_scale",
]


def joint_positions(plans: pd.DataFrame) -> dict[tuple, np.ndarray]:
    """(scenario, method, repeat) -> positions [N, H, 2] from a guided_plans table."""
    out = {}
    ordered = plans.sort_values(["scenario", "method", "repeat", "agent", "t"])
    for key, group in ordered.groupby(["scenario", "method", "repeat"], sort=False):
        n, horizon = group.agent.nunique(), group.t.nunique()
        out[key] = group[["x", "y"]].to_numpy(float).reshape(n, horizon, 2)
    return out


def evaluate_plans(plans: pd.DataFrame) -> pd.DataFrame:
    """metric_table: one row per (scenario, method, repeat) with the interference metrics,
    the collision measures of `joint_conflicts`, the strict criterion's verdict
    (`mrdiff.evaluation.success.joint_success`, its time the plan's seconds: strict_success,
    failure and its measures), the largest step and step ratio over the robots (the
    plan-quality check's bounds), and `paired` (the repeat is one of the paired repeats the
    rates are summarised over)."""
    rows, mazes = [], {}
    firsts = plans[plans.t == 0].sort_values(["scenario", "method", "repeat", "agent"])
    by_key = {k: g for k, g in firsts.groupby(["scenario", "method", "repeat"], sort=False)}
    for (scenario, method, repeat), positions in joint_positions(plans).items():
        first = by_key[(scenario, method, repeat)]
        maze_name = first.maze.iloc[0]
        maze = mazes.setdefault(maze_name, load_maze(maze_name))
        goals = first[["goal_x", "goal_y"]].to_numpy(float)
        steps, ratio = step_ratios(positions)
        rows.append(
            {
                "scenario": scenario,
                "method": method,
                "repeat": int(repeat),
                "n_robots": len(positions),
                "paired": bool(first.paired.iloc[0]) if "paired" in first else True,
                **interference(positions, goals, maze),
                **joint_conflicts(positions, maze),
                **_strict(positions, goals, maze, float(first.plan_seconds.iloc[0])),
                "max_step_m": float(steps.max()),
                "max_step_ratio": float(ratio.max()),
                "plan_seconds": float(first.plan_seconds.iloc[0]),
                "attempt": int(first.attempt.iloc[0]) if "attempt" in first else 0,
            }
        )
    return pd.DataFrame(rows)


def _strict(positions, goals, maze, seconds: float) -> dict:
    """The criterion's verdict as metric_table columns: its success as strict_success, less
    the per-reason flags (failure names the first) and the closest pair (joint_conflicts'
    min_step_separation_m is the same number)."""
    verdict = joint_success(positions, goals, maze, seconds=seconds)
    left_out = {f"{reason}_ok" for reason in FAILURE_REASONS} | {"min_pair_distance_m"}
    renamed = {"success": "strict_success"}
    return {renamed.get(k, k): v for k, v in verdict.items() if k not in left_out}


def success_rates(metrics: pd.DataFrame, *, confidence: float = 0.95) -> pd.DataFrame:
    """Per (scenario, method): the share of collision-free joint plans over every plan
    (`success`, in [0, 1]), its Wilson interval and the number of plans; the share that the
    first sample already made collision-free (`first_success`; below `success` only for a
    method whose plans are sampled again), and the most seconds any one plan took. With the
    strict criterion's columns: `strict_success` with its interval, and the plans failing by
    each reason (`failed_pair`, `failed_wall`, ...)."""
    rows = []
    for (scenario, method), group in metrics.groupby(["scenario", "method"]):
        hits, plans = int(group.collision_free.sum()), len(group)
        low, high = wilson_interval(hits, plans, confidence=confidence)
        row = {"scenario": scenario, "method": method, "success": hits / plans}
        first = group.collision_free & (group.get("attempt", 0) == 0)
        row["first_success"] = float(first.mean())
        row["plan_seconds_max"] = float(group.get("plan_seconds", pd.Series([np.nan])).max())
        row["n_robots"] = int(group.n_robots.iloc[0])
        if "strict_success" in group:
            strict = int(group.strict_success.sum())
            strict_low, strict_high = wilson_interval(strict, plans, confidence=confidence)
            row |= {"strict_success": strict / plans, "strict_low": strict_low}
            row |= {"strict_high": strict_high}
            row |= {f"failed_{r}": int((group.failure == r).sum()) for r in FAILURE_REASONS}
        rows.append(row | {"success_low": low, "success_high": high, "plans": plans})
    return pd.DataFrame(rows)


def summarise(metrics: pd.DataFrame) -> pd.DataFrame:
    """Mean and std per (scenario, method) over the paired repeats, with each rate's delta to
    that scenario's baseline (points), its relative change (delta / baseline), the paired
    measures of `paired_deltas`, and the collision-free rate of `success_rates` over every
    plan, with the largest step and step ratio of any plan."""
    everything = metrics
    if "paired" in metrics:
        metrics = metrics[metrics.paired]
    columns = [
        "r_agent",
        "r_obs",
        "goal_error_m",
        "min_separation_m",
        "path_length_m",
        "in_wall_pct",
        "plan_seconds",
    ]
    summary = metrics.groupby(["scenario", "method"])[columns].agg(["mean", "std"])
    summary.columns = [f"{c}_{stat}" for c, stat in summary.columns]
    summary = summary.reset_index()
    for column in ("r_agent", "r_obs"):
        baseline = summary[summary.method == "baseline"].set_index("scenario")[f"{column}_mean"]
        reference = summary.scenario.map(baseline)
        summary[f"{column}_delta"] = summary[f"{column}_mean"] - reference
        # The relative change; NaN where the baseline's rate is 0.
        summary[f"{column}_relative"] = summary[f"{column}_delta"] / reference.where(reference > 0)
    summary = summary.merge(paired_deltas(metrics), on=["scenario", "method"], how="left")
    if "collision_free" not in everything:
        return summary
    worst = everything.groupby(["scenario", "method"])[["max_step_m", "max_step_ratio"]].max()
    summary = summary.merge(success_rates(everything), on=["scenario", "method"], how="left")
    return summary.merge(worst.reset_index(), on=["scenario", "method"], how="left")


PAIRED = ("r_agent", "r_obs", "path_length_m")
"""The metrics whose method-minus-baseline difference gets a paired confidence measure."""


def paired_deltas(metrics: pd.DataFrame, *, confidence: float = 0.95) -> pd.DataFrame:
    """Per (scenario, method) other than baseline: for each of PAIRED, the std of the
    per-repeat difference to the baseline of the same repeat (same noise), its bootstrap
    interval (`{m}_ci_low`, `{m}_ci_high`) and signed-rank p-value (`{m}_p`); empty columns
    where a scenario has no baseline or fewer than 2 shared repeats."""
    rows = []
    for (scenario, method), group in metrics.groupby(["scenario", "method"]):
        base = metrics[(metrics.scenario == scenario) & (metrics.method == "baseline")]
        pairs = group.merge(base, on="repeat", suffixes=("", "_base"))
        row = {"scenario": scenario, "method": method}
        if method != "baseline" and len(pairs) >= 2:
            for name in PAIRED:
                stats = paired_comparison(pairs[f"{name}_base"], pairs[name], confidence=confidence)
                row |= {
                    f"{name}_delta_std": stats["delta_std"],
                    f"{name}_ci_low": stats["ci_low"],
                    f"{name}_ci_high": stats["ci_high"],
                    f"{name}_p": stats["p_signed_rank"],
                }
        rows.append(row)
    columns = ["scenario", "method"] + [
        f"{name}_{stat}" for name in PAIRED for stat in ("delta_std", "ci_low", "ci_high", "p")
    ]
    return pd.DataFrame(rows).reindex(columns=columns)


def sweep_summary(metrics: pd.DataFrame) -> pd.DataFrame:
    """Mean and std of R_agent and R_obs per scenario and ``guidance_scale`` of a lambda
    sweep's metric rows, with each mean's delta to that scenario's lambda = 0 (no guidance:
    the baseline). Rows without a ``scenario`` column count as one scenario."""
    metrics = metrics.assign(scenario=metrics.get("scenario", "validation"))
    baselines = metrics[metrics.guidance_scale == 0].scenario.unique()
    missing = sorted(set(metrics.scenario) - set(baselines))
    if missing:
        raise ValueError(
            f"the sweep needs its lambda = 0 rows (the baseline) to take deltas; scenarios "
            f"{missing} have none"
        )
    grouped = metrics.groupby(["scenario", "guidance_scale"])[["r_agent", "r_obs"]]
    summary = grouped.agg(["mean", "std"])
    summary.columns = [f"{c}_{stat}" for c, stat in summary.columns]
    summary = summary.reset_index().sort_values(["scenario", "guidance_scale"], ignore_index=True)
    base = summary[summary.guidance_scale == 0].set_index("scenario")
    for rate in ("r_agent", "r_obs"):
        summary[f"{rate}_delta"] = summary[f"{rate}_mean"] - summary.scenario.map(
            base[f"{rate}_mean"]
        )
    return summary


def choose_guidance_scale(summary: pd.DataFrame, *, max_obs_rise: float) -> float:
    """The lambda with the largest mean R_agent drop over the sweep's scenarios among those
    that lower R_agent on every scenario with an R_obs rise within max_obs_rise points on
    every one (the criterion of docs/decisions.md); the smaller lambda on a tie; 0 when no
    lambda qualifies."""
    fine = (summary.r_obs_delta <= max_obs_rise) & (summary.r_agent_delta < 0)
    per_scale = summary.assign(fine=fine).groupby("guidance_scale")
    allowed = per_scale.fine.all()
    drops = per_scale.r_agent_delta.mean()[allowed]
    if drops.empty:
        return 0.0
    ranked = drops.reset_index().sort_values(["r_agent_delta", "guidance_scale"])
    return float(ranked.iloc[0].guidance_scale)


def guidance_verdict(
    summary: pd.DataFrame, methods: list[str], min_reduction: float, outside_noise: bool
) -> tuple[bool, dict]:
    """Whether, on every scenario of `summarise`'s rows, each of methods lowers the mean
    R_agent below the baseline's by min_reduction points (and, when outside_noise, with its
    paired interval below 0); with the deltas and intervals behind it."""
    rows = summary.set_index(["scenario", "method"])
    deltas, intervals = {}, {}
    for name in summary.scenario.unique():
        for method in methods:
            if (name, method) in rows.index and (name, "baseline") in rows.index:
                row = rows.loc[(name, method)]
                deltas[f"{name}.{method}"] = float(row.r_agent_delta)
                intervals[f"{name}.{method}"] = [
                    float(row.r_agent_ci_low),
                    float(row.r_agent_ci_high),
                ]
    large = all(d <= -min_reduction for d in deltas.values())
    clear = all(high < 0 for _, high in intervals.values()) or not outside_noise
    metadata = {
        "r_agent_delta": deltas,
        "r_agent_ci95": intervals,
        "min_reduction": min_reduction,
        "outside_noise": outside_noise,
    }
    return bool(deltas) and large and clear, metadata
