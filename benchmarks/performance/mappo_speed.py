"""Paper-profile MAPPO: training wall time, the team's evaluation and the critic's sense.

Trains `MappoConfig()` (the paper profile: 2M rows, the first three quarters on 4-robot
teams, the rest on every team size) for each --seeds, then reports per seed:
  - training wall time and rows/s (the machine's load makes single runs vary);
  - the evaluation (128 deterministic episodes): mean, median and max final formation error,
    success rate (every robot within 0.5 m of its formation target);
  - the critic on 1,000 synthetic states each (mrdiff/critics/joint.py): share preferring the
    formation to the same state with two robots overlapping, and how grad V acts on two
    robots 0.3 m apart (separating share, each robot's component pointing away).
The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.mappo_speed   (or --quick for a smoke run)
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from benchmarks.common import argument_parser
from mrdiff.critics.joint import critic_from_state, overlap_preference, separation_rates
from mrdiff.rl.mappo import MappoConfig, train_mappo


def measure(config: MappoConfig) -> dict:
    stored = train_mappo(config)
    critic, offsets = critic_from_state(stored), np.asarray(stored["offsets"])
    evaluation = stored["evaluation"]
    return {
        "seed": config.ppo.seed,
        "train_seconds": round(stored["wall_seconds"], 1),
        "rows_per_second": round(stored["global_step"] / stored["wall_seconds"]),
        "formation_error_mean_m": round(evaluation["formation_error"], 3),
        "formation_error_median_m": round(evaluation["formation_error_median"], 3),
        "formation_error_max_m": round(evaluation["formation_error_max"], 3),
        "success_rate": round(evaluation["success_rate"], 3),
        "overlap_preference": overlap_preference(critic, offsets, count=1000),
        **{f"grad_{k}": v for k, v in separation_rates(critic, offsets, count=1000).items()},
    }


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--quick", action="store_true", help="50k rows, 8 copies, 8 episodes")
    args = parser.parse_args()
    base = MappoConfig()
    if args.quick:
        base = dataclasses.replace(
            base,
            ppo=dataclasses.replace(base.ppo, total_steps=8 * 4 * 64 * 24),
            num_envs=8,
            eval_episodes=8,
        )
    results = []
    for seed in args.seeds:
        config = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, seed=seed))
        result = measure(config)
        print(" ".join(f"{k}={v}" for k, v in result.items()), flush=True)
        results.append(result)
    print(json.dumps({"runs": results}))


if __name__ == "__main__":
    main()
