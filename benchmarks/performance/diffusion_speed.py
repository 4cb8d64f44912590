"""Diffusion cost on this machine: training time per epoch and sampling time for 4 agents.

For each U-Net width, trains --steps optimiser steps of batch 32 on random H = 176
trajectories (the cost does not depend on the data) and extrapolates to one epoch of
--trajectories and to the paper's 40 epochs; then times sampling 4 trajectories with DDPM
(256 steps) and DDIM (32 steps). The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.diffusion_speed   (--quick for a smoke run)
"""

from __future__ import annotations

import json
import time

import torch

from benchmarks.common import argument_parser
from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion

WIDTHS = {
    "dim16_mults124": (16, (1, 2, 4)),
    "dim32_mults124": (32, (1, 2, 4)),
    "dim32_mults148": (32, (1, 4, 8)),
}


def measure(dim: int, mults: tuple[int, ...], args) -> dict:
    config = DiffusionConfig(dim=dim, dim_mults=mults, n_steps=args.n_steps)
    low, high = -torch.ones(4), torch.ones(4)
    model = TrajectoryDiffusion(config, 176, low, high)
    optimizer = torch.optim.Adam(model.model.parameters(), lr=1e-3)
    x0, cond = torch.rand(32, 176, 4) * 2 - 1, torch.rand(32, 4) * 2 - 1
    for step in range(args.steps + 2):
        if step == 2:  # the first steps pay one-off allocation costs
            start = time.perf_counter()
        loss = model.loss(x0, cond)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    per_step = (time.perf_counter() - start) / args.steps
    epoch = per_step * -(-args.trajectories // 32)
    starts, goals = torch.full((4, 2), -11.0), torch.full((4, 2), 11.0)
    timings = {}
    ddim = {"method": "ddim", "ddim_steps": min(32, args.n_steps)}
    for method, kwargs in (("ddpm", {}), ("ddim", ddim)):
        start = time.perf_counter()
        model.sample(starts, goals, seed=0, **kwargs)
        timings[method] = time.perf_counter() - start
    return {
        "params": sum(p.numel() for p in model.model.parameters()),
        "train_step_ms": 1000 * per_step,
        "epoch_s": epoch,
        "forty_epochs_min": 40 * epoch / 60,
        "sample_4_ddpm_s": timings["ddpm"],
        "sample_4_ddim32_s": timings["ddim"],
    }


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--steps", type=int, default=20, help="timed training steps")
    parser.add_argument("--trajectories", type=int, default=2_800)
    parser.add_argument("--n-steps", type=int, default=256, help="denoising steps")
    parser.add_argument("--quick", action="store_true", help="3 steps, 16 denoising steps")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.n_steps = 3, 16
    torch.manual_seed(0)
    torch.set_num_threads(2)
    results = {name: measure(dim, mults, args) for name, (dim, mults) in WIDTHS.items()}
    print(
        f"{'width':16} {'params':>10} {'step ms':>8} {'epoch s':>8} {'40 ep min':>9} "
        f"{'DDPM 4 s':>9} {'DDIM32 4 s':>10}"
    )
    for name, r in results.items():
        print(
            f"{name:16} {r['params']:>10,} {r['train_step_ms']:>8.0f} {r['epoch_s']:>8.1f} "
            f"{r['forty_epochs_min']:>9.1f} {r['sample_4_ddpm_s']:>9.2f} "
            f"{r['sample_4_ddim32_s']:>10.2f}"
        )
    flat = {f"{name}_{k}": v for name, r in results.items() for k, v in r.items()}
    print(json.dumps({"threads": torch.get_num_threads(), **flat}))


if __name__ == "__main__":
    main()
