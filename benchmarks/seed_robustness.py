"""The guided drop per training seed: is one run's claim a property of the method or of a seed?

For each seed, materialises diffusion_checkpoint, mappo_critic, guided_plans and metric_table
with both training seeds set to it (every other value from the profile; single_agent_policy
and trajectories are shared and come from the cache), through the Dagster CLI in the mrdiff
home, then reads that seed's metric_table. Prints, per seed and method, the R_agent and R_obs
deltas to the baseline with their paired 95 % bootstrap intervals over the repeats, then the
mean and spread of each drop over the seeds; writes the same as JSON and a figure.

Each seed costs one diffusion and one MAPPO training (about 13 min on a quiet 2-core CPU);
a seed already materialised with the same code and config is a cache hit. The first seed is
materialised again last (a cache hit), so the home's latest assets are the profile's own.

The joint and the set critic side by side at N = 4 (do they guide alike?) are two runs:
`--critic joint --scenarios paper` and `--critic set --scenarios paper`; each row also gives
the seed's MAPPO team's 4-robot formation error.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python benchmarks/seed_robustness.py
     [--seeds 0 1 2] [-c configs/paper.yaml] [--critic set] [--scenarios paper]
     [--out docs/seed_robustness.png]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import dagster as dg
import matplotlib
import numpy as np
import yaml

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mrdiff.evaluation import summarise  # noqa: E402
from pipeline.storage import load_latest  # noqa: E402

SELECTION = "diffusion_checkpoint,mappo_critic,guided_plans,metric_table"
SEEDED = ("diffusion_checkpoint", "mappo_critic")
DAGSTER = str(Path(sys.executable).with_name("dagster"))


def seeded_config(profile: dict, seed: int) -> dict:
    config = json.loads(json.dumps(profile))  # a deep copy
    for op in SEEDED:
        config.setdefault("ops", {}).setdefault(op, {}).setdefault("config", {})["seed"] = seed
    return config


def with_overrides(profile: dict, critic: str | None, scenarios: list[str] | None) -> dict:
    """The profile with mappo_critic's critic and guided_plans' scenarios replaced (None:
    the profile's own)."""
    config = json.loads(json.dumps(profile))
    ops = config.setdefault("ops", {})
    if critic is not None:
        ops.setdefault("mappo_critic", {}).setdefault("config", {})["critic"] = critic
    if scenarios is not None:
        ops.setdefault("guided_plans", {}).setdefault("config", {})["scenarios"] = scenarios
    return config


def materialise(profile: dict, seed: int) -> None:
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as handle:
        yaml.safe_dump(seeded_config(profile, seed), handle)
    command = [DAGSTER, "asset", "materialize", "-m", "pipeline", "--select", SELECTION]
    print(f"== seed {seed}: {' '.join(command)} -c {handle.name}", flush=True)
    subprocess.run([*command, "-c", handle.name], check=True)
    Path(handle.name).unlink()


def seed_rows(seed: int) -> list[dict]:
    with dg.DagsterInstance.get() as instance:
        metrics = load_latest(instance, "metric_table")
        team = load_latest(instance, "mappo_critic")
    formation = float(team["evaluation"]["formation_error"])
    summary = summarise(metrics)
    worst_wall = metrics.groupby(["scenario", "method"]).in_wall_pct.max()
    rows = []
    for row in summary[summary.method != "baseline"].itertuples():
        base = summary[(summary.scenario == row.scenario) & (summary.method == "baseline")]
        path = float(base.path_length_m_mean.iloc[0])
        rows.append(
            {
                "seed": seed,
                "critic": team["config"].get("critic", "joint"),
                "formation_error_m": formation,
                "scenario": row.scenario,
                "method": row.method,
                "baseline_r_agent": float(base.r_agent_mean.iloc[0]),
                "baseline_r_obs": float(base.r_obs_mean.iloc[0]),
                "path_change": float(row.path_length_m_mean / path - 1),
                "in_wall_pct_max": float(worst_wall[(row.scenario, row.method)]),
                **{
                    f"{rate}_{stat}": float(getattr(row, f"{rate}_{stat}"))
                    for rate in ("r_agent", "r_obs")
                    for stat in ("delta", "ci_low", "ci_high", "p")
                },
            }
        )
    return rows


def over_seeds(rows: list[dict]) -> list[dict]:
    out = []
    for key in sorted({(r["scenario"], r["method"]) for r in rows}):
        group = [r for r in rows if (r["scenario"], r["method"]) == key]
        drops = np.array([r["r_agent_delta"] for r in group])
        obs = np.array([r["r_obs_delta"] for r in group])
        out.append(
            {
                "scenario": key[0],
                "method": key[1],
                "seeds": len(group),
                "r_agent_delta_mean": float(drops.mean()),
                "r_agent_delta_std": float(drops.std(ddof=1)) if len(group) > 1 else 0.0,
                "r_agent_delta_max": float(drops.max()),
                "r_obs_delta_mean": float(obs.mean()),
                "r_obs_delta_std": float(obs.std(ddof=1)) if len(group) > 1 else 0.0,
                "every_seed_negative": bool((drops < 0).all()),
            }
        )
    return out


def plot(rows: list[dict], path: Path) -> None:
    methods = sorted({r["method"] for r in rows})
    seeds = sorted({r["seed"] for r in rows})
    figure, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
    for m, method in enumerate(methods):
        for s, seed in enumerate(seeds):
            row = next(r for r in rows if r["method"] == method and r["seed"] == seed)
            x = m + (s - (len(seeds) - 1) / 2) * 0.2
            low, high = row["r_agent_ci_low"], row["r_agent_ci_high"]
            error = [[row["r_agent_delta"] - low], [high - row["r_agent_delta"]]]
            ax.errorbar(x, row["r_agent_delta"], yerr=error, fmt="o", color=f"C{s}", capsize=3)
    for s, seed in enumerate(seeds):
        ax.plot([], [], "o", color=f"C{s}", label=f"training seed {seed}")
    ax.axhline(0, color="black", lw=0.8)
    ax.axhline(-13.6, color="grey", ls="--", lw=0.8, label="the paper's drop (-13.6)")
    ax.set_xticks(range(len(methods)), methods)
    ax.set_ylabel("R_agent - baseline (points)")
    ax.set_title("guided drop per training seed, 95 % paired bootstrap interval")
    ax.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("-c", "--config", default="configs/paper.yaml")
    parser.add_argument("--critic", choices=["joint", "set"], help="mappo_critic's critic")
    parser.add_argument("--scenarios", nargs="+", help="guided_plans' scenarios")
    parser.add_argument("--out", type=Path, default=Path("seed_robustness.png"))
    args = parser.parse_args()
    profile = with_overrides(
        yaml.safe_load(Path(args.config).read_text()), args.critic, args.scenarios
    )
    rows = []
    for seed in args.seeds:
        materialise(profile, seed)
        rows.extend(seed_rows(seed))
    if len(args.seeds) > 1:
        materialise(profile, args.seeds[0])  # the home's latest is the first seed again
    print(
        "seed  critic  formation m  scenario  method            baseline  R_agent delta [95 % CI]"
        "   R_obs delta   path   robots in a wall (worst repeat)"
    )
    for r in rows:
        print(
            f"{r['seed']:>4}  {r['critic']:<6}  {r['formation_error_m']:11.2f}  "
            f"{r['scenario']:<8}  {r['method']:<16}  {r['baseline_r_agent']:6.1f}"
            f"   {r['r_agent_delta']:+6.1f}"
            f" [{r['r_agent_ci_low']:+.1f}, {r['r_agent_ci_high']:+.1f}]"
            f"   {r['r_obs_delta']:+5.1f}   {r['path_change']:+.1%}   {r['in_wall_pct_max']:.0f} %"
        )
    summary = over_seeds(rows)
    for s in summary:
        print(
            f"over {s['seeds']} seeds, {s['scenario']} {s['method']}: R_agent delta "
            f"{s['r_agent_delta_mean']:+.1f} +- {s['r_agent_delta_std']:.1f} (worst "
            f"{s['r_agent_delta_max']:+.1f}; negative for every seed: {s['every_seed_negative']}),"
            f" R_obs delta {s['r_obs_delta_mean']:+.1f} +- {s['r_obs_delta_std']:.1f}"
        )
    plot(rows, args.out)
    print(f"figure: {args.out}")
    formation = [r["formation_error_m"] for r in rows if r["method"] == rows[0]["method"]]
    if len(formation) > 1:
        print(
            f"4-robot formation error over {len(formation)} seeds: {np.mean(formation):.2f} +- "
            f"{np.std(formation, ddof=1):.2f} m"
        )
    print(json.dumps({"config": args.config, "rows": rows, "over_seeds": summary}))


if __name__ == "__main__":
    main()
