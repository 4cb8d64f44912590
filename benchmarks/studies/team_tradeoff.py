"""What each team size pays in walls for its guided drop: the lambda sweep read per team size.

Reads the latest lambda_sweep_summary of the mrdiff home (run `make sweep`) and, for each
validation scenario, the relative R_agent drop (delta / baseline) against the R_obs rise at
every lambda, so that team sizes compare at the same wall cost. Prints the table, and the
largest relative drop each scenario reaches within an R_obs rise of --max-obs-rise points
(the sweep criterion's bound); --out writes the figure.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python -m benchmarks.studies.team_tradeoff
     [--max-obs-rise 3] [--lambdas 0.002 0.005 0.01 0.02 0.05 0.1] [--out docs/team_tradeoff.png]
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from benchmarks.common import argument_parser, stored


def tradeoff(summary: pd.DataFrame, lambdas: list[float]) -> pd.DataFrame:
    """Per scenario and lambda: the relative drop (delta / baseline mean) and the R_obs rise."""
    base = summary[summary.guidance_scale == 0].set_index("scenario").r_agent_mean
    rows = summary[summary.guidance_scale.isin(lambdas)].copy()
    rows["relative_drop"] = -rows.r_agent_delta / rows.scenario.map(base)
    return rows[["scenario", "guidance_scale", "relative_drop", "r_obs_delta"]].reset_index(
        drop=True
    )


def best_within(table: pd.DataFrame, max_obs_rise: float) -> dict[str, float]:
    """Per scenario, the largest relative drop among lambdas within the R_obs bound (0 if none)."""
    fine = table[table.r_obs_delta <= max_obs_rise]
    best = fine.groupby("scenario").relative_drop.max()
    return {s: float(best.get(s, 0.0)) for s in table.scenario.unique()}


def plot(table: pd.DataFrame, max_obs_rise: float, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for scenario, rows in table.groupby("scenario"):
        rows = rows.sort_values("guidance_scale")
        ax.plot(rows.r_obs_delta, 100 * rows.relative_drop, "o-", label=scenario)
        for row in rows.itertuples():
            ax.annotate(
                f"{row.guidance_scale:g}",
                (row.r_obs_delta, 100 * row.relative_drop),
                fontsize=6,
                xytext=(3, -8),
                textcoords="offset points",
            )
    ax.axvline(max_obs_rise, color="grey", ls="--", lw=0.8, label="the sweep's R_obs bound")
    ax.set(
        xlabel="R_obs rise (points)",
        ylabel="R_agent drop (% of the baseline)",
        title="guided: R_agent drop against wall cost (labels: lambda)",
    )
    ax.set_xscale("symlog", linthresh=1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--max-obs-rise", type=float, default=3.0)
    parser.add_argument(
        "--lambdas", type=float, nargs="+", default=[0.002, 0.005, 0.01, 0.02, 0.05, 0.1]
    )
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    summary = stored("lambda_sweep_summary")
    table = tradeoff(summary, args.lambdas)
    print(table.round(3).to_string(index=False))
    best = best_within(table, args.max_obs_rise)
    for scenario, drop in best.items():
        print(f"{scenario}: largest drop within +{args.max_obs_rise:g} R_obs: {drop:.0%}")
    if args.out:
        plot(table, args.max_obs_rise, args.out)
        print(f"figure: {args.out}")
    print(json.dumps({"best_within": best, "max_obs_rise": args.max_obs_rise}))


if __name__ == "__main__":
    main()
