"""Where the latest diffusion_checkpoint loses plan quality: its steps by index, and how
exactly it rebuilds a training trajectory at each noise level.

1. Held-out plans (the plan-quality check's 100 pairs and seed): the check's figures, the
   median step at the first and last indices (next to the inpainted start and goal) and
   the 99th-percentile step.
2. Reconstruction: for 256 training trajectories noised to level t (start and goal
   inpainted as in training), the distance between the network's predicted clean
   trajectory and the true one, in metres: at the first generated state, mid-plan and over
   all states. This separates what the network cannot represent (an error at t = 0, where
   the input is already clean) from what the sampler accumulates.
Prints both tables and, last, one JSON line.

Run (after make run): MRDIFF_HOME=.mrdiff DAGSTER_HOME=.mrdiff/dagster \\
     .venv/bin/python -m benchmarks.studies.diffusion_quality
"""

from __future__ import annotations

import json

import numpy as np
import torch

from benchmarks.common import diffusion_stage, stored
from mrdiff.diffusion.model import from_checkpoint
from mrdiff.diffusion.training import trajectory_array
from mrdiff.guidance.wall_safety import held_out_quality
from mrdiff.maze import load_maze

LEVELS = (0, 10, 30, 60, 100, 150, 200, 255)


def reconstruction_errors(model, states: np.ndarray, pairs: np.ndarray, seed: int = 0) -> list:
    """Median position error (m) of the predicted tau_0 at each noise level in LEVELS."""
    x0 = model.normalise(torch.tensor(states))  # a copy: the table's array is read-only
    pairs = torch.as_tensor(pairs)
    cond = model.condition(pairs[:, :2], pairs[:, 2:])
    metres = (model.high - model.low)[:2] / 2
    generator = torch.Generator().manual_seed(seed)
    rows = []
    with torch.no_grad():
        for level in LEVELS:
            if level >= model.config.n_steps:
                continue
            t = torch.full((len(x0),), level)
            noise = torch.randn(x0.shape, generator=generator)
            x_t = model.inpaint(model.schedule.q_sample(x0, t, noise), cond)
            predicted = model.schedule.predict_x0(x_t, t, model.predict_noise(x_t, t, cond))
            error = ((predicted - x0)[..., :2] * metres).norm(dim=-1)  # [B, H]
            rows.append(
                {
                    "t": level,
                    "first_m": float(error[:, 1].median()),
                    "mid_m": float(error[:, error.shape[1] // 2].median()),
                    "all_m": float(error[:, 1:-1].median()),
                }
            )
    return rows


def main() -> None:
    checkpoint, table = stored("diffusion_checkpoint", "trajectories")
    model = from_checkpoint(checkpoint)
    defaults = diffusion_stage()
    quality, (plans, _, _) = held_out_quality(
        model, load_maze(defaults.maze), defaults.eval_pairs, defaults.eval_seed
    )
    steps = np.linalg.norm(np.diff(plans[..., :2], axis=1), axis=-1)
    ends = {
        "first_steps_m": np.median(steps[:, :3], axis=0).round(3).tolist(),
        "last_steps_m": np.median(steps[:, -3:], axis=0).round(3).tolist(),
        "p99_step_m": float(np.percentile(steps, 99)),
    }
    print(f"prediction {model.config.prediction}, dim {model.config.dim}")
    for key, value in {**quality, **ends}.items():
        print(f"  {key:<22} {value}")
    states, pairs = trajectory_array(table, model.config.columns)
    rows = reconstruction_errors(model, states[:256], pairs[:256])
    print("  t    first state m   mid-plan m   all states m   (median error of predicted tau_0)")
    for row in rows:
        print(f"  {row['t']:<4} {row['first_m']:10.2f} {row['mid_m']:12.2f} {row['all_m']:12.2f}")
    print(json.dumps({"quality": quality, **ends, "reconstruction": rows}))


if __name__ == "__main__":
    main()
