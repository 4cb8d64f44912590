"""The summaries of the metric, execution, problem and sweep tables as the numbers an
experiment tracker logs (flat "scenario.method.measure" keys) and as markdown tables."""

from __future__ import annotations

import numpy as np
import pandas as pd


def metric_summary_numbers(summary: pd.DataFrame) -> dict[str, float]:
    """`summarise`'s rows flattened: R_agent and R_obs mean, std, delta and relative delta per
    scenario and method, the paired measures of each delta, and the collision-free share."""
    flat = {}
    for row in summary.itertuples():
        for name in ("r_agent", "r_obs"):
            prefix = f"{row.scenario}.{row.method}.{name}"
            flat[f"{prefix}_mean"] = getattr(row, f"{name}_mean")
            flat[f"{prefix}_std"] = getattr(row, f"{name}_std")
            flat[f"{prefix}_delta"] = getattr(row, f"{name}_delta")
            flat[f"{prefix}_relative"] = getattr(row, f"{name}_relative")
            if row.method != "baseline":  # the paired measures of the delta
                for stat in ("delta_std", "ci_low", "ci_high", "p"):
                    flat[f"{prefix}_{stat}"] = getattr(row, f"{name}_{stat}")
        for name in ("success", "success_low", "success_high"):
            flat[f"{row.scenario}.{row.method}.{name}"] = getattr(row, name)
    return flat


def _paired(row, name: str) -> str:
    """'[low, high], p' of a method's delta to the baseline; '' for the baseline itself."""
    low = getattr(row, f"{name}_ci_low")
    if row.method == "baseline" or not np.isfinite(low):
        return ""
    return (
        f"[{low:+.1f}, {getattr(row, f'{name}_ci_high'):+.1f}], p {getattr(row, f'{name}_p'):.3f}"
    )


def metric_summary_markdown(summary: pd.DataFrame) -> str:
    """The mean +- std per scenario and method, with the delta to the scenario's baseline,
    its 95 % paired bootstrap interval and signed-rank p-value."""
    lines = [
        "| scenario | method | collision-free % [95 % Wilson] | first sample % | R_agent % "
        "| delta | 95 % CI, p | relative | R_obs % | delta | 95 % CI, p | goal error m "
        "| min separation m | path m | largest step m, ratio | plan s (most) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary.itertuples():
        success = (
            f"{100 * row.success:.0f} [{100 * row.success_low:.0f}, "
            f"{100 * row.success_high:.0f}] of {row.plans}"
        )
        lines.append(
            f"| {row.scenario} | {row.method} | {success} | {100 * row.first_success:.0f} "
            f"| {row.r_agent_mean:.1f} +- {row.r_agent_std:.1f} "
            f"| {row.r_agent_delta:+.1f} | {_paired(row, 'r_agent')} | {row.r_agent_relative:+.0%} "
            f"| {row.r_obs_mean:.1f} +- {row.r_obs_std:.1f} "
            f"| {row.r_obs_delta:+.1f} | {_paired(row, 'r_obs')} | {row.goal_error_m_mean:.1e} "
            f"| {row.min_separation_m_mean:.2f} | {row.path_length_m_mean:.1f} "
            f"| {row.max_step_m:.2f}, {row.max_step_ratio:.1f} "
            f"| {row.plan_seconds_mean:.1f} ({row.plan_seconds_max:.1f}) |"
        )
    return "\n".join(lines)


def execution_summary_numbers(summary: pd.DataFrame) -> dict[str, float]:
    """`execution_summary`'s means per scenario and method and the contact share's paired
    difference to the baseline."""
    flat = {}
    for row in summary.itertuples():
        for name in ("r_agent", "car_contact_pct", "wall_contact_pct", "goal_reach_pct"):
            flat[f"{row.scenario}.{row.method}.{name}_mean"] = getattr(row, f"{name}_mean")
        flat[f"{row.scenario}.{row.method}.car_contact_pct_delta"] = row.car_contact_pct_delta
    return flat


def execution_summary_markdown(summary: pd.DataFrame) -> str:
    """Planned and executed side by side per scenario and method (mean +- std over repeats),
    with the paired difference to the baseline in car-contact share (95 % t interval)."""
    lines = [
        "| scenario | method | R_agent % planned | executed | R_obs % planned | executed | "
        "car-car contact % | vs baseline | car-wall contact % | at goal % | tracking m mean | "
        "max | flipped |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.itertuples():
        lines.append(
            f"| {r.scenario} | {r.method} | {r.r_agent_planned_mean:.1f} +- "
            f"{r.r_agent_planned_std:.1f} | {r.r_agent_mean:.1f} +- {r.r_agent_std:.1f} "
            f"| {r.r_obs_planned_mean:.1f} | {r.r_obs_mean:.1f} "
            f"| {r.car_contact_pct_mean:.1f} +- {r.car_contact_pct_std:.1f} "
            f"| {r.car_contact_pct_delta:+.1f} +- {r.car_contact_pct_delta_ci95:.1f} "
            f"| {r.wall_contact_pct_mean:.1f} | {r.goal_reach_pct_mean:.0f} "
            f"| {r.tracking_error_mean_m_mean:.2f} | {r.tracking_error_max_m_mean:.2f} "
            f"| {r.flipped_cars_mean:.1f} |"
        )
    return "\n".join(lines)


def problem_summary_numbers(summary: pd.DataFrame) -> dict[str, float]:
    """`problem_summary`'s success, its interval, median seconds, clean car runs and robots
    on the maze's shortest route per planner."""
    names = (
        "success", "success_low", "success_high", "median_seconds", "cars_clean", "routed_robots"
    )  # fmt: skip
    return {
        f"{r.planner}.{name}": float(getattr(r, name))
        for r in summary.itertuples()
        for name in names
    }


def problem_summary_markdown(summary: pd.DataFrame) -> str:
    """Each planner's strict successes on a problem set, failures by reason, time and cars."""
    lines = [
        "| planner | success | 95 % interval | pair | wall | dynamics | goal | time "
        "| median s to success | cars clean | robots routed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.itertuples():
        lines.append(
            f"| {r.planner} | {r.success:.0%} of {r.problems} | {r.success_low:.0%}-"
            f"{r.success_high:.0%} | {r.failed_pair} | {r.failed_wall} | {r.failed_dynamics} "
            f"| {r.failed_goal} | {r.failed_time} | {r.median_seconds_to_success:.1f} "
            f"| {r.cars_clean:.0%} | {r.routed_robots} |"
        )
    return "\n".join(lines)


def sweep_markdown(summary: pd.DataFrame, chosen: float) -> str:
    """The lambda sweep's rows per scenario and lambda, the chosen lambda marked."""
    lines = [
        "| scenario | lambda | R_agent % | delta | R_obs % | delta |",
        "|---|---|---|---|---|---|",
    ]
    for row in summary.itertuples():
        mark = " (chosen)" if row.guidance_scale == chosen else ""
        lines.append(
            f"| {row.scenario} | {row.guidance_scale:g}{mark} "
            f"| {row.r_agent_mean:.1f} +- {row.r_agent_std:.1f} "
            f"| {row.r_agent_delta:+.1f} | {row.r_obs_mean:.1f} +- {row.r_obs_std:.1f} "
            f"| {row.r_obs_delta:+.1f} |"
        )
    return "\n".join(lines)
