"""The plan-quality figures of one trained diffusion model under several smoothing taus.

Smoothing acts at sampling only, so one model serves every tau. The taus are compared on
held-out pairs drawn with seeds other than the check's (7777 when tau was chosen, now
20261218), so that the check's pairs stay a test; `--seeds 20261218 --pairs 400` reports
them. Figures are means over the seeds' pairs (the largest step and the largest ratio: the
largest over them). E.g., on the pipeline's model:

  MRDIFF_HOME=.mrdiff DAGSTER_HOME=.mrdiff/dagster .venv/bin/python \\
      -m benchmarks.studies.diffusion_smoothing --taus 0 30 100 300 1000

`--checkpoint PATH` takes a model saved by `benchmarks.studies.diffusion_variants save=PATH`
instead.
`--time N` prints instead the seconds of one sample of N plans per tau, the taus taken in
turn 4 times (the median), so that what the smoothing costs is measured side by side.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from benchmarks.common import argument_parser, stored, with_smoothing
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.guidance.wall_safety import held_out_quality
from mrdiff.maze import load_maze


def quality(model: TrajectoryDiffusion, maze, seeds: list[int], pairs: int) -> dict[str, float]:
    """The check's plan quality (`held_out_quality`) on `pairs` pairs per seed, over seeds."""
    rows = [held_out_quality(model, maze, pairs, seed)[0] for seed in seeds]
    largest = ("max_step_m", "max_step_ratio", "start_error_m", "goal_error_m")
    return {
        key: float(max(r[key] for r in rows) if key in largest else np.mean([r[key] for r in rows]))
        for key in rows[0]
    }


def sample_seconds(checkpoint: dict, taus: list[float], n: int, repeats: int = 4) -> dict:
    """{tau: median seconds of one sample of n plans}, the taus interleaved per repeat."""
    models = {tau: with_smoothing(checkpoint, tau) for tau in taus}
    starts, goals = torch.full((n, 2), -10.0), torch.full((n, 2), 10.0)
    seconds = {tau: [] for tau in taus}
    for repeat in range(repeats):
        for tau, model in models.items():
            begin = time.perf_counter()
            model.sample(starts, goals, seed=repeat)
            seconds[tau].append(time.perf_counter() - begin)
    return {tau: float(np.median(values)) for tau, values in seconds.items()}


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--taus", type=float, nargs="+", default=[0, 30, 100, 300, 1000])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1234, 4321, 2468, 1357])
    parser.add_argument("--pairs", type=int, default=100, help="pairs per seed")
    parser.add_argument("--maze", default="paper")
    parser.add_argument("--checkpoint", help="a saved checkpoint (default: the pipeline's)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--time", type=int, metavar="N", help="time a sample of N plans")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.checkpoint:
        checkpoint = torch.load(args.checkpoint, weights_only=True)
    else:
        checkpoint = stored("diffusion_checkpoint")
    if args.time:
        for tau, seconds in sample_seconds(checkpoint, args.taus, args.time).items():
            print(f"tau {tau:g}: {seconds:.2f} s for {args.time} plans (median of 4)")
        return
    maze = load_maze(args.maze)
    print(f"seeds {args.seeds}, {args.pairs} pairs each, maze {args.maze}")
    print("| tau | wall contact | plans in a wall | largest step m | largest ratio | jump share |")
    print("|---|---|---|---|---|---|")
    for tau in args.taus:
        q = quality(with_smoothing(checkpoint, tau), maze, args.seeds, args.pairs)
        print(
            f"| {tau:g} | {100 * q['wall_contact_share']:.2f} % | "
            f"{100 * q['plans_in_wall_share']:.1f} % | {q['max_step_m']:.2f} | "
            f"{q['max_step_ratio']:.2f} | {100 * q['jump_share']:.2f} % |",
            flush=True,
        )


if __name__ == "__main__":
    main()
