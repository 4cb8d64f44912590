"""Where a jump beside the goal comes from: the control point before the goal, traced
through the reverse process, for the check's plans that jump.

For held-out pairs (by default seed 7777, the check's pairs when this was written), sampled
without smoothing, it prints each jumping plan's ratio (largest step over its median step),
its length and the distance of the second-last control point from the goal in the predicted
clean plan at several denoising steps t, beside what the data would put there: the training
trajectories' own offset is proportional to their length (their median offset / length is
printed). An offset fixed at t = T-1 is the network's prior from (start, goal) alone, not an
error of the last, nearly clean steps.

  MRDIFF_HOME=.mrdiff DAGSTER_HOME=.mrdiff/dagster .venv/bin/python \\
      -m benchmarks.studies.diffusion_end_trace
"""

from __future__ import annotations

import numpy as np
import torch

from benchmarks.common import argument_parser, stored, with_smoothing
from mrdiff.diffusion.spline import fit_control_points
from mrdiff.diffusion.training import trajectory_array
from mrdiff.envs.maze_nav import MazeNavConfig
from mrdiff.maze import load_maze

TRACED = (255, 128, 32, 8, 0)


def data_figures(model, table) -> dict[str, float]:
    """The training trajectories' own end: the median |second-last control point - goal| /
    length and its correlation with the length; the last step over the median step (median,
    p99); the share with any step over 3x their median."""
    states, _ = trajectory_array(table, model.config.columns)
    states = torch.tensor(states)
    points = fit_control_points(
        model.basis, states, start_points=model.rest_rows, goal_points=model.goal_rows
    )
    offset = (points[:, -1 - model.goal_rows] - points[:, -1]).norm(dim=-1).numpy()
    steps = states.diff(dim=1).norm(dim=-1).numpy()
    length, median = steps.sum(axis=1), np.median(steps, axis=1)
    last = steps[:, -1] / median
    return {
        "offset_per_metre": float(np.median(offset / length)),
        "offset_length_correlation": float(np.corrcoef(offset, length)[0, 1]),
        "last_step_ratio_median": float(np.median(last)),
        "last_step_ratio_p99": float(np.percentile(last, 99)),
        "jump_share": float((steps.max(axis=1) / median > 3).mean()),
    }


def trace(model, starts, goals, seed: int):
    """Plans [B, H, 2] and {t: |second-last control point - goal| (m) [B]} of the predicted
    clean plan, the sampler's own steps and noise (as `sample`, seeded alike)."""
    starts, goals = torch.as_tensor(starts).float(), torch.as_tensor(goals).float()
    generator = torch.Generator().manual_seed(seed)
    x = torch.randn((len(starts), model.length, model.state_dim), generator=generator)
    cond = model.condition(starts, goals)
    x = model.inpaint(x, cond)
    offsets = {}
    with torch.no_grad():
        for t in reversed(range(model.config.n_steps)):
            noise = torch.randn(x.shape, generator=generator)
            if t in TRACED:
                tt = torch.full((len(x),), t, dtype=torch.long)
                x0 = model.schedule.predict_x0(x, tt, model.predict_noise(x, tt, cond))
                clean = model.unnormalise(model.inpaint(x0.clamp(-1, 1), cond))
                offsets[t] = (clean[:, -1 - model.goal_rows] - goals).norm(dim=-1).numpy()
            x = model.reverse_step(x, t, cond, noise)
    return model.states(x).numpy(), offsets


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7777)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    checkpoint, table = stored("diffusion_checkpoint", "trajectories")
    model = with_smoothing(checkpoint, 0.0)
    maze = load_maze("paper")
    starts, goals = MazeNavConfig().sample_pairs(maze, args.pairs, np.random.default_rng(args.seed))
    plans, offsets = trace(model, starts, goals, args.seed)
    steps = np.linalg.norm(np.diff(plans, axis=1), axis=-1)
    ratio = steps.max(axis=1) / np.median(steps, axis=1)
    data = data_figures(model, table)
    per_metre = data["offset_per_metre"]
    print(
        f"data: second-last control point {100 * per_metre:.2f} % of the length from the goal "
        f"(median; correlation with the length {data['offset_length_correlation']:.3f}); last "
        f"step {data['last_step_ratio_median']:.2f}x the median step (p99 "
        f"{data['last_step_ratio_p99']:.2f}x); {100 * data['jump_share']:.2f} % of trajectories "
        "have a step over 3x their median"
    )
    print(f"{(ratio > 3).sum()} of {len(ratio)} plans jump (ratio > 3), unsmoothed")
    header = " | ".join(f"t = {t}" for t in TRACED)
    print(f"| plan | ratio | length m | data-like offset m | {header} |")
    print("|---" * (4 + len(TRACED)) + "|")
    for i in np.argsort(-ratio)[: int((ratio > 3).sum())]:
        length = steps[i].sum()
        cells = " | ".join(f"{offsets[t][i]:.2f}" for t in TRACED)
        print(f"| {i} | {ratio[i]:.1f} | {length:.1f} | {per_metre * length:.2f} | {cells} |")


if __name__ == "__main__":
    main()
