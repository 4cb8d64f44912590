"""Charts of numbers: training curves, histograms, distances over time, rates by method,
the lambda sweep and the seed study."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mrdiff.evaluation.metrics import nearest_neighbour_distance
from mrdiff.plots.canvas import ROUTE_COLOUR, figure

__all__ = [
    "plot_curve",
    "plot_histogram",
    "plot_robot_curves",
    "plot_nearest_neighbour",
    "plot_rates",
    "plot_success_by_team",
    "plot_sweep",
    "plot_seed_study",
]


def plot_curve(
    steps, values, *, title: str, ylabel: str, xlabel: str = "env steps", ylim=None
) -> Figure:
    """One training curve (e.g. the rolling success rate, window 50 episodes)."""
    fig, ax = figure()
    ax.plot(np.asarray(steps), np.asarray(values), color=ROUTE_COLOUR, linewidth=1.8)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_histogram(values: np.ndarray, *, title: str, xlabel: str, bins: int = 30) -> Figure:
    """Histogram of one quantity (e.g. geodesic route lengths)."""
    fig, ax = figure()
    ax.hist(np.asarray(values), bins=bins, color=ROUTE_COLOUR, alpha=0.85)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    fig.tight_layout()
    return fig


def plot_robot_curves(
    x, values, *, title: str, ylabel: str, xlabel: str = "env steps", labels=None
) -> Figure:
    """One line per robot: values [T, N] against x [T] (e.g. distance to formation target)."""
    values = np.asarray(values, dtype=float)
    fig, ax = figure()
    for i in range(values.shape[1]):
        label = labels[i] if labels is not None else f"robot {i}"
        ax.plot(np.asarray(x), values[:, i], linewidth=1.6, label=label, gid=f"robot_{i}")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    fig.tight_layout()
    return fig


def plot_nearest_neighbour(panels: dict, *, threshold: float, title: str) -> Figure:
    """Each robot's distance to its nearest other robot over t, one panel per method:
    panels maps a title to positions [N, H, 2]; the interference threshold drawn."""
    fig = Figure(figsize=(5.2 * len(panels), 3.8), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)[0]
    for ax, (name, positions) in zip(axes, panels.items(), strict=True):
        nearest = nearest_neighbour_distance(np.asarray(positions, dtype=float))
        for i, gaps in enumerate(nearest):
            ax.plot(gaps, color=f"C{i % 10}", linewidth=1.3, label=f"robot {i}")
        ax.axhline(threshold, color="black", linestyle="--", linewidth=1.0)
        ax.text(1, threshold, f" rho_agent {threshold:.3f} m", va="bottom", fontsize=8)
        under = 100 * (nearest < threshold).mean()
        ax.set_title(f"{name}: {under:.1f} % of robot-steps under rho_agent")
        ax.set_xlabel("t (step)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("nearest other robot (m)")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_rates(summary, *, title: str) -> Figure:
    """R_agent and R_obs (mean with a std error bar) per method, from `summarise`'s rows."""
    fig = Figure(figsize=(8, 4), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    methods = list(summary["method"])
    for ax, name, label in zip(
        axes, ("r_agent", "r_obs"), ("R_agent (%)", "R_obs (%)"), strict=True
    ):
        means, stds = summary[f"{name}_mean"], summary[f"{name}_std"].fillna(0.0)
        ax.bar(methods, means, yerr=stds, capsize=5, color=[f"C{i}" for i in range(len(methods))])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.tick_params(axis="x", labelrotation=35)
        for label in ax.get_xticklabels():
            label.set_horizontalalignment("right")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_success_by_team(
    summary,
    *,
    title: str,
    columns: tuple[str, str, str] = ("success", "success_low", "success_high"),
    ylabel: str = "collision-free joint plans (%)",
) -> Figure:
    """A share of joint plans (%) against the team size, one line per method, with its Wilson
    interval as error bars, from `summarise`'s rows: n_robots and `columns`, the share and
    its interval's ends (the strict criterion's are strict_success, strict_low, strict_high)."""
    share, low, high = columns
    fig, ax = figure((6.5, 4.2))
    for i, (method, rows) in enumerate(summary.sort_values("n_robots").groupby("method")):
        rate = 100 * rows[share].to_numpy()
        spread = [rate - 100 * rows[low].to_numpy(), 100 * rows[high].to_numpy() - rate]
        ax.errorbar(
            rows.n_robots, rate, yerr=spread, fmt="o-", capsize=4, label=method, color=f"C{i}"
        )
    ax.set(xlabel="robots N", ylabel=ylabel, ylim=(-3, 103), title=title)
    ax.set_xticks(sorted(summary.n_robots.unique()))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_sweep(summary, *, chosen: float, title: str) -> Figure:
    """R_agent and R_obs (mean +- std) against lambda, one line per scenario, from
    `sweep_summary`; the chosen lambda marked."""
    fig = Figure(figsize=(8, 4), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    summary = summary.assign(scenario=summary.get("scenario", "validation"))
    scales = summary["guidance_scale"].to_numpy(float)
    # Linear up to the smallest lambda swept, logarithmic above: 0 and 0.002 ... 100 all show.
    linthresh = scales[scales > 0].min() if (scales > 0).any() else 1.0
    for ax, name, label in zip(
        axes, ("r_agent", "r_obs"), ("R_agent (%)", "R_obs (%)"), strict=True
    ):
        for scenario, rows in summary.groupby("scenario", sort=False):
            means, stds = rows[f"{name}_mean"], rows[f"{name}_std"].fillna(0.0)
            ax.errorbar(rows["guidance_scale"], means, yerr=stds, marker="o", capsize=4)
            ax.lines[-1].set_label(str(scenario))
        ax.axvline(chosen, color="C3", linestyle="--", label=f"chosen lambda = {chosen:g}")
        ax.set_xscale("symlog", linthresh=linthresh)
        ax.set_xlim(-0.5 * linthresh, max(scales.max(), linthresh) * 1.5)  # no negative half
        ax.set_xlabel("lambda")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_seed_study(rows, summary, *, title: str) -> Figure:
    """One scenario over training seeds: per method, one point per seed and the mean with
    its interval, for R_agent, R_obs, the drop against the baseline and the collision-free
    rate; ``rows`` from `seed_rows`, ``summary`` from `over_seeds`."""
    panels = (
        ("r_agent", "R_agent (%)"),
        ("r_obs", "R_obs (%)"),
        ("r_agent_delta", "R_agent - baseline (points)"),
        ("success_pct", "collision-free plans (%)"),
    )
    fig = Figure(figsize=(12, 3.8), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels))
    methods = list(summary["method"])
    seeds = sorted(rows["seed"].unique())
    offsets = np.linspace(-0.25, 0.25, len(seeds)) if len(seeds) > 1 else np.zeros(1)
    for ax, (name, label) in zip(axes, panels, strict=True):
        for m, method in enumerate(methods):
            mine = rows[rows.method == method].set_index("seed")
            for s, seed in enumerate(seeds):
                if seed in mine.index:
                    ax.plot(m + offsets[s], mine.loc[seed, name], "o", color=f"C{s}", ms=4)
            mean = summary.iloc[m]
            spread = [
                [mean[f"{name}_mean"] - mean[f"{name}_ci_low"]],
                [mean[f"{name}_ci_high"] - mean[f"{name}_mean"]],
            ]
            ax.errorbar(
                m + 0.4, mean[f"{name}_mean"], yerr=spread, fmt="D", color="black", capsize=4, ms=5
            )
        ax.set_xticks(range(len(methods)), methods)
        ax.tick_params(axis="x", labelrotation=20, labelsize=7)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[2].axhline(0, color="black", lw=0.8)
    axes[3].set_ylim(-3, 103)
    for s, seed in enumerate(seeds):
        axes[0].plot([], [], "o", color=f"C{s}", label=f"seed {seed}")
    axes[0].errorbar([], [], yerr=[], fmt="D", color="black", label="mean, 95 % t interval")
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return fig
