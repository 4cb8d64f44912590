"""Training the trajectory diffusion model: the trajectory table as arrays, one optimiser
step with its weight average (EMA), and the epochs over the data set.

The model, its loss and its samplers are `mrdiff.diffusion.model`'s; training fits the
min-max normaliser to the data (with knots, to the spline's control points fitted to each
trajectory) and returns the EMA weights as the sampling model.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable

import numpy as np
import pandas as pd
import torch

from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.diffusion.spline import bspline_basis, fit_control_points
from mrdiff.numerics import torch_threads

__all__ = ["trajectory_array", "train_step", "train_diffusion"]


def trajectory_array(
    table: pd.DataFrame, columns: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """States [K, H, len(columns)] and (start, goal) [K, 4] from the long-format table."""
    table = table.sort_values(["traj_id", "t"])
    n, horizon = table.traj_id.nunique(), int(table.t.max()) + 1
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"trajectory table lacks columns {missing}; it has {list(table.columns)}")
    states = table[list(columns)].to_numpy(np.float32).reshape(n, horizon, len(columns))
    firsts = table[table.t == 0]
    pairs = firsts[["start_x", "start_y", "goal_x", "goal_y"]].to_numpy(np.float32)
    return states, pairs


def train_step(
    model: TrajectoryDiffusion,
    ema: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    x0: torch.Tensor,
    cond: torch.Tensor,
    generator: torch.Generator | None = None,
) -> float:
    """One optimiser step on the batch (x0, cond), then the EMA copy follows; the loss."""
    model.model.train()
    loss = model.loss(x0, cond, generator)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    with torch.no_grad():
        # One call over every tensor of the network (the same numbers as a loop of lerp_).
        averaged, current = list(ema.parameters()), list(model.model.parameters())
        torch._foreach_lerp_(averaged, current, 1 - model.config.ema_decay)
    return loss.item()


def train_diffusion(
    table: pd.DataFrame, config: DiffusionConfig, log: Callable[[int, dict], None] | None = None
) -> tuple[TrajectoryDiffusion, dict]:
    """Train on the trajectory table; returns the EMA model and the loss curves."""
    log = log or (lambda step, metrics: None)
    with torch_threads(config.torch_threads):
        torch.manual_seed(config.seed)
        states, pairs = trajectory_array(table, config.columns)
        horizon = states.shape[1]
        if config.knots:
            data = fit_control_points(
                bspline_basis(config.knots, horizon),
                torch.tensor(states),
                start_points=config.start_rows,
                goal_points=config.goal_rows,
            )
        else:
            data = torch.tensor(states)  # a copy: the table's array is read-only
        low = data.reshape(-1, data.shape[-1]).min(0).values
        high = data.reshape(-1, data.shape[-1]).max(0).values
        high = torch.where(high - low < 1e-6, low + 1.0, high)  # constant columns
        model = TrajectoryDiffusion(config, horizon, low, high)
        ema = copy.deepcopy(model.model).requires_grad_(False)
        x0, goals = model.normalise(data), torch.tensor(pairs)
        cond = model.condition(goals[:, :2], goals[:, 2:])
        # fused: one kernel over every tensor, not CPU's default loop over them
        # (docs/decisions.md, "Close to the hardware").
        optimizer = torch.optim.Adam(model.model.parameters(), lr=config.learning_rate, fused=True)
        generator = torch.Generator().manual_seed(config.seed)
        step, per_epoch, start = 0, [], time.perf_counter()
        for epoch in range(config.epochs):
            order = torch.randperm(len(x0), generator=generator)
            total, batches = 0.0, 0
            for begin in range(0, len(order), config.batch_size):
                mb = order[begin : begin + config.batch_size]
                loss = train_step(model, ema, optimizer, x0[mb], cond[mb], generator)
                step += 1
                total, batches = total + loss, batches + 1
                log(step, {"loss": loss})
            per_epoch.append(total / batches)
            log(
                step,
                {
                    "epoch_loss": per_epoch[-1],
                    "epoch": epoch + 1,
                    "seconds": time.perf_counter() - start,
                },
            )
        model.model.load_state_dict(ema.state_dict())
        model.model.eval()
        return model, {
            "epoch_loss": per_epoch,
            "steps": step,
            "wall_seconds": time.perf_counter() - start,
        }
