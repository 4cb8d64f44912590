"""benchmarks.studies.diffusion_smoothing: one stored model under another tau
(`benchmarks.common.with_smoothing`), and the figures it aggregates over seeds."""

import numpy as np
import torch

from benchmarks.common import with_smoothing
from benchmarks.studies import diffusion_smoothing
from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.envs.maze_nav import MazeNavConfig
from mrdiff.evaluation.metrics import max_plan_step, plan_quality
from mrdiff.maze import load_maze


def _stored() -> dict:
    torch.manual_seed(0)
    config = DiffusionConfig(knots=8, n_steps=4, dim=8, dim_mults=(1, 2), smoothing=0.0)
    low, high = torch.tensor([-15.0, -15.0]), torch.tensor([15.0, 15.0])
    return TrajectoryDiffusion(config, 24, low, high).checkpoint()


def test_another_tau_keeps_the_weights_and_smooths_with_it():
    stored = _stored()
    plain, smoothed = (with_smoothing(stored, tau) for tau in (0.0, 50.0))
    assert plain.smoother is None and smoothed.config.smoothing == 50.0
    for a, b in zip(plain.model.parameters(), smoothed.model.parameters(), strict=True):
        assert torch.equal(a, b)
    starts, goals = torch.tensor([[-10.0, -9.0]]), torch.tensor([[-6.0, -9.0]])
    rough, smooth = (m.sample(starts, goals, seed=0) for m in (plain, smoothed))

    # The smoothed plan accelerates less (an untrained network's plan is rough).
    def accel(p):
        return (p[0, 2:] - 2 * p[0, 1:-1] + p[0, :-2]).square().sum()

    assert accel(smooth) < accel(rough)


def test_figures_are_means_over_seeds_and_the_largest_step_is_the_largest():
    model = with_smoothing(_stored(), 10.0)
    maze = load_maze("paper")
    q = diffusion_smoothing.quality(model, maze, [1, 2], 3)
    rows = []
    for seed in (1, 2):
        starts, goals = MazeNavConfig().sample_pairs(maze, 3, np.random.default_rng(seed))
        plans = model.sample(torch.as_tensor(starts), torch.as_tensor(goals), seed=seed).numpy()
        rows.append(plan_quality(plans, starts, goals, maze, max_step=max_plan_step()))
    assert q["max_step_m"] == max(r["max_step_m"] for r in rows)
    assert np.isclose(q["wall_contact_share"], np.mean([r["wall_contact_share"] for r in rows]))
    assert q["goal_error_m"] < 1e-4  # inpainted


def test_sample_seconds_times_every_tau():
    seconds = diffusion_smoothing.sample_seconds(_stored(), [0.0, 10.0], 2, repeats=1)
    assert sorted(seconds) == [0.0, 10.0] and all(s > 0 for s in seconds.values())
