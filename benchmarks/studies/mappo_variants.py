"""MAPPO's team and critic by training variant: does the actor learn to reach the target?

Trains each --variants in turn, one after another (never two trainings at once on this
2-core machine), from the paper profile's MappoConfig with the variant's changes, and prints
per variant: the training's wall time, then per evaluated team size (4, 8, 16) the
evaluation's success rate (every robot within 0.5 m of its place at the target), final
formation error (mean and max over 128 deterministic episodes) and mean final distance to
the goal. Each variant's stored dict (what mappo_critic stores) goes to --out-dir as
<variant>.pt, for `benchmarks.studies.critic_variants` to plan with.

Variants:
  profile          the profile before the warm-up: 7 team sizes from the start, one gradient
                   clip for actor and critic
  separate_clip    the same, the actor's and the critic's gradients clipped apart
  per_size_norm    separate_clip, advantages normalised within each team size
  four             4-robot teams only (64 copies), gradients clipped apart
  four_shared      4-robot teams only, one clip
  warmup           half the rows on 4-robot teams, then the 7 sizes; gradients clipped apart
  warmup75         the same with three quarters of the rows on 4-robot teams (the profile's
                   default now)

Run: .venv/bin/python -m benchmarks.studies.mappo_variants [--variants profile four]
     [--out-dir mappo_variants] [--seed 0]
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from benchmarks.common import argument_parser
from mrdiff.rl.mappo import MappoConfig, train_mappo

SEVEN = (2, 3, 4, 6, 8, 12, 16)


def variant_config(name: str, seed: int) -> MappoConfig:
    """The paper profile's MappoConfig with variant `name`'s changes (each variant sets the
    warm-up and the clip itself, so it does not follow the profile's defaults)."""
    changes = {
        "profile": ({"team_sizes": SEVEN, "warmup_share": 0.0}, {"clip_separately": False}),
        "separate_clip": ({"team_sizes": SEVEN, "warmup_share": 0.0}, {"clip_separately": True}),
        "per_size_norm": (
            {"team_sizes": SEVEN, "warmup_share": 0.0},
            {"clip_separately": True, "norm_adv_per_group": True},
        ),
        "four": ({"team_sizes": (4,), "warmup_share": 0.0}, {"clip_separately": True}),
        "four_shared": ({"team_sizes": (4,), "warmup_share": 0.0}, {"clip_separately": False}),
        "warmup": ({"team_sizes": SEVEN, "warmup_share": 0.5}, {"clip_separately": True}),
        "warmup75": ({"team_sizes": SEVEN, "warmup_share": 0.75}, {"clip_separately": True}),
    }
    if name not in changes:
        raise SystemExit(f"unknown variant {name!r}; accepted: {sorted(changes)}")
    top, ppo = changes[name]
    base = MappoConfig()
    ppo = dataclasses.replace(base.ppo, seed=seed, **ppo)
    return dataclasses.replace(base, ppo=ppo, eval_team_sizes=(8, 16), **top)


def summary(name: str, stored: dict) -> dict:
    row = {"variant": name, "train_seconds": round(stored["wall_seconds"], 1)}
    for n, result in sorted(stored["evaluation_by_size"].items(), key=lambda kv: int(kv[0])):
        row[n] = {
            "success": result["success_rate"],
            "formation_error": round(result["formation_error"], 3),
            "formation_error_max": round(result["formation_error_max"], 3),
            "goal_distance": round(float(np.mean(result["goal_distance"])), 2),
        }
    return row


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--variants", nargs="+", default=["profile", "four"])
    parser.add_argument("--out-dir", type=Path, default=Path("mappo_variants"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    configs = {name: variant_config(name, args.seed) for name in args.variants}
    args.out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, config in configs.items():
        stored = train_mappo(config)
        torch.save(stored, args.out_dir / f"{name}.pt")
        row = summary(name, stored)
        rows.append(row)
        print(f"{name}: trained in {row['train_seconds']:.0f} s", flush=True)
        for n in ("4", "8", "16"):
            r = row[n]
            print(
                f"  {n:>2} robots: success {100 * r['success']:5.1f} %  formation error"
                f" {r['formation_error']:.3f} m (max {r['formation_error_max']:.2f})"
                f"  to goal {r['goal_distance']:5.2f} m",
                flush=True,
            )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
