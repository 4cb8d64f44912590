"""Prioritized planning on the single-robot diffusion model (the idea of MMD's MMD-PP).

Robots are planned one after another in priority order; robot k is sampled with a cost
guide that keeps it apart from the already fixed plans of robots 1..k-1 at every t (the
separation cost against fixed plans), plus the wall term. The guide acts on the last
`window` share of the reverse steps only, as every guide here does, so the unguided steps
before are the same for every robot and run once for all of them as one batch; from there
each robot in turn runs the guided steps alone. The per-step noise is given (the joint
sampler's `step_noise`), so the plans pair with the other methods'.

Order rule: the robot whose start is nearest the group's goal first (the leaders of the
group go first; ties by robot index). A robot that finds no free plan is not re-planned:
its guided plan is kept, and the joint plan counts as not collision-free.
"""

from __future__ import annotations

import numpy as np
import torch

from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.guidance import GuidanceConfig, JointGuide
from mrdiff.maze import Maze

__all__ = ["priority_order", "prioritized_sample"]


def priority_order(starts: np.ndarray, group_goal: np.ndarray) -> np.ndarray:
    """Robots [N] by distance of their start [N, 2] to the group's goal, nearest first."""
    distance = np.linalg.norm(np.asarray(starts, float) - np.asarray(group_goal, float), axis=-1)
    return np.argsort(distance.round(6), kind="stable")


@torch.no_grad()
def prioritized_sample(
    model: TrajectoryDiffusion,
    starts: torch.Tensor,
    goals: torch.Tensor,
    *,
    n_robots: int,
    order: np.ndarray,
    guidance: GuidanceConfig,
    maze: Maze | None,
    initial_noise: torch.Tensor,
    step_noise: torch.Tensor,
    steps: int | None = None,
) -> torch.Tensor:
    """Plans [R * N, H, state] (physical units; row r * N + i is robot i of repeat r), robot
    order[k] guided away from the plans of order[:k] of its repeat; initial_noise
    [R * N, K, state], step_noise [T, R * N, K, state] and steps as
    `TrajectoryDiffusion.sample` takes them."""
    if sorted(int(i) for i in order) != list(range(n_robots)):
        raise ValueError(f"order must be a permutation of 0..{n_robots - 1}, got {list(order)}")
    if len(starts) % n_robots:
        raise ValueError(f"batch {len(starts)} is not a multiple of {n_robots} robots")
    starts, goals = torch.as_tensor(starts).float(), torch.as_tensor(goals).float()
    cond = model.condition(starts, goals)
    x = model.inpaint(initial_noise, cond)
    model.model.eval()
    schedule, visits = model.sampling_plan(steps)
    network = model.sampling_network(x, torch.zeros(len(x), dtype=torch.long), cond)
    guided_below = round(guidance.window * model.config.n_steps)
    early = [visit for visit in visits if visit[0] >= guided_below]
    late = [visit for visit in visits if visit[0] < guided_below]
    x = model.denoise(x, cond, early, schedule, network, step_noise=step_noise)
    repeats = len(x) // n_robots
    plans = torch.zeros(len(x), model.horizon, model.state_dim)
    done: list[int] = []
    for robot in order:
        rows = torch.arange(repeats) * n_robots + int(robot)
        fixed = plans.reshape(repeats, n_robots, *plans.shape[1:])[:, done, :, :2]
        guide = JointGuide(model, guidance, n_robots=1, maze=maze, fixed=fixed)
        mine = model.denoise(
            x[rows], cond[rows], late, schedule, network, guide, step_noise[:, rows]
        )
        plans[rows] = model.finish(mine, starts[rows], goals[rows])
        done.append(int(robot))
    return plans
