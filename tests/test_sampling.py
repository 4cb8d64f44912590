"""The sampler's speed-ups keep its plans: the frozen network, and strided DDPM."""

import dataclasses

import numpy as np
import pytest
import torch

from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.diffusion.schedule import NoiseSchedule
from mrdiff.maze import Maze
from mrdiff.planning.methods import PlanningConfig
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import Scenario

OPEN = Maze("open", (-15.0, -15.0, 15.0, 15.0), np.zeros((0, 4)))
SMALL = DiffusionConfig(knots=16, n_steps=32, dim=8, dim_mults=(1, 2), torch_threads=1)


def _model(seed: int = 0) -> TrajectoryDiffusion:
    torch.manual_seed(seed)
    return TrajectoryDiffusion(SMALL, 40, torch.full((2,), -12.0), torch.full((2,), 12.0))


def _inputs(model: TrajectoryDiffusion, rows: int):
    g = torch.Generator().manual_seed(rows)
    x = torch.randn(rows, model.length, model.state_dim, generator=g)
    t = torch.randint(0, SMALL.n_steps, (rows,), generator=g)
    return x, t, torch.randn(rows, 4, generator=g)


def test_the_frozen_network_gives_the_modules_outputs_to_the_bit_at_any_batch():
    model = _model()
    for rows in (1, 3, 40):
        x, t, cond = _inputs(model, rows)
        with torch.no_grad():
            frozen = model.sampling_network(x, t, cond)(x, t, cond)
            assert torch.equal(frozen, model.model(x, t, cond))
    with torch.no_grad(), pytest.raises(ValueError, match="expected x of shape"):
        model.predict_noise(torch.randn(2, 8, 2), t[:2], cond[:2])


def test_the_frozen_network_follows_steps_loaded_weights_and_swapped_modules():
    model, other = _model(0), _model(1)
    x, t, cond = _inputs(model, 5)
    with torch.no_grad():
        before = model.predict_noise(x, t, cond)
        first = model.sampling_network(x, t, cond)
        for p in model.model.parameters():  # an in-place update, as an optimiser step makes
            p.mul_(1.01)
        stepped = model.predict_noise(x, t, cond)
        assert not torch.equal(stepped, before)
        assert model.sampling_network(x, t, cond) is not first
        model.model.load_state_dict(other.model.state_dict())
        assert torch.equal(model.predict_noise(x, t, cond), other.predict_noise(x, t, cond))
        model.model = other.model  # another module altogether
        assert torch.equal(model.sampling_network(x, t, cond)(x, t, cond), other.model(x, t, cond))
        for seed in (2, 3):  # each new module may reuse the freed one's address
            model.model = _model(seed).model
            assert torch.equal(
                model.predict_noise(x, t, cond), _model(seed).predict_noise(x, t, cond)
            )
    assert model.model.training  # tracing leaves the module's mode as it found it
    with torch.enable_grad():  # a call that needs a gradient takes the module itself
        x = x.requires_grad_(True)
        (gradient,) = torch.autograd.grad(model.predict_noise(x, t, cond).sum(), x)
    assert gradient.abs().sum() > 0


def test_a_sample_with_the_frozen_network_equals_one_with_the_module():
    model = _model()
    starts, goals = torch.tensor([[-5.0, -5.0], [4.0, 3.0]]), torch.tensor([[5.0, 5.0], [-4, 0]])
    frozen = model.sample(starts, goals, seed=0)
    model.sampling_network = lambda x, t, cond: model.model
    assert torch.equal(frozen, model.sample(starts, goals, seed=0))


def test_a_respaced_schedule_keeps_the_noise_level_of_every_visited_step():
    full = NoiseSchedule(32, "cosine")
    times = np.array([0, 5, 10, 20, 31])
    short = full.respaced(times)
    assert short.n_steps == 5
    torch.testing.assert_close(short.alphas_cumprod, full.alphas_cumprod[times], rtol=1e-6, atol=0)
    # Step 2 goes from abar_10 to abar_5: beta = 1 - abar_10 / abar_5, and the posterior
    # variance beta (1 - abar_5) / (1 - abar_10), by hand from the full schedule.
    abar = full.alphas_cumprod.double()
    beta = 1 - abar[10] / abar[5]
    assert short.betas[2].item() == pytest.approx(beta.item(), rel=1e-5)
    variance = beta * (1 - abar[5]) / (1 - abar[10])
    assert short.posterior_variance[2].item() == pytest.approx(variance.item(), rel=1e-5)
    assert short.posterior_variance[0].item() == 0.0  # the last step adds no noise
    every = full.respaced(np.arange(32))
    torch.testing.assert_close(every.posterior_variance, full.posterior_variance)
    with pytest.raises(ValueError, match="non-negative and increasing, got \\[5, 1\\]"):
        full.respaced(np.array([5, 1]))
    with pytest.raises(ValueError, match="below n_steps = 32, got 32"):
        full.respaced(np.array([0, 32]))


def test_fewer_steps_visit_evenly_spaced_times_and_the_guide_sees_them():
    model = _model()
    assert model.sampling_times().tolist() == list(range(31, -1, -1))
    assert model.sampling_times(32).tolist() == list(range(31, -1, -1))
    assert model.sampling_times(4).tolist() == [31, 21, 10, 0]
    assert model.sampling_times(1).tolist() == [31]  # one prediction from pure noise
    for bad in (0, 33, 2.5):
        with pytest.raises(ValueError, match=rf"an int in \[1, 32\] .*got {bad}"):
            model.sampling_times(bad)
    seen = []

    def spy(x, t):
        seen.append(t)
        return torch.zeros_like(x)

    starts, goals = torch.tensor([[-5.0, -5.0]]), torch.tensor([[5.0, 5.0]])
    plans = model.sample(starts, goals, seed=0, guide=spy, steps=4)
    assert seen == [31, 21, 10, 0]
    assert torch.equal(plans[:, 0, :2], starts) and torch.equal(plans[:, -1, :2], goals)
    single = model.sample(starts, goals, seed=0, steps=1)  # the clean plan predicted at T - 1
    assert torch.isfinite(single).all() and torch.equal(single[:, -1, :2], goals)
    with pytest.raises(ValueError, match="DDIM sampler takes no guide"):
        model.sample(starts, goals, guide=spy, method="ddim")


def test_all_steps_given_as_a_count_are_the_full_sampler_and_noise_follows_time():
    model = _model()
    starts, goals = torch.tensor([[-5.0, -5.0], [4.0, 3.0]]), torch.tensor([[5.0, 5.0], [-4, 0]])
    noise = torch.randn(2, model.length, 2, generator=torch.Generator().manual_seed(1))
    step_noise = torch.randn(32, 2, model.length, 2, generator=torch.Generator().manual_seed(2))
    kwargs = {"initial_noise": noise, "step_noise": step_noise}
    full = model.sample(starts, goals, **kwargs)
    assert torch.equal(full, model.sample(starts, goals, steps=32, **kwargs))
    # With 4 steps the sampler reads the noise of times 31, 21, 10 (t = 0 adds none): the
    # other times' noise does not change the plan, theirs does.
    short = model.sample(starts, goals, steps=4, **kwargs)
    unread = step_noise.clone()
    unread[[i for i in range(32) if 31 - i not in (31, 21, 10)]] = 7.0
    assert torch.equal(
        short, model.sample(starts, goals, steps=4, **{**kwargs, "step_noise": unread})
    )
    read = step_noise.clone()
    read[31 - 21] += 1.0
    assert not torch.equal(
        short, model.sample(starts, goals, steps=4, **{**kwargs, "step_noise": read})
    )


def test_every_method_plans_on_fewer_steps_and_a_bad_count_fails_before_planning():
    scenario = Scenario("pair", start=(-5.0, 0.0), goal=(5.0, 0.0), offsets=((0, 0.6), (0, -0.6)))
    model, methods = _model(), ("baseline", "collision_cost", "prioritized")
    short = PlanningConfig(methods=methods, repeats=2, success_repeats=2, sampling_steps=4)
    table = plan_scenario(model, None, scenario, short, maze=OPEN)
    full = plan_scenario(
        model, None, scenario, dataclasses.replace(short, sampling_steps=None), OPEN
    )
    for method in methods:
        mine, theirs = (t[t.method == method][["x", "y"]].to_numpy() for t in (table, full))
        assert np.isfinite(mine).all() and not np.array_equal(mine, theirs)
    # The prioritized sampler runs the unguided steps once for all robots, then each alone.
    spy = []
    model.reverse_step = lambda x, t, *args: spy.append(t) or x
    plan_scenario(model, None, scenario, dataclasses.replace(short, methods=("prioritized",)), OPEN)
    assert spy == [31, 21, 10, 0, 0]  # window 0.25 guides t < 8: t = 0, each robot alone
    with pytest.raises(ValueError, match=r"sampling steps must be an int in \[1, 32\].*got 64"):
        plan_scenario(_model(), None, scenario, dataclasses.replace(short, sampling_steps=64), OPEN)
    with pytest.raises(ValueError, match="sampling_steps must be >= 1 or None"):
        PlanningConfig(sampling_steps=0)
