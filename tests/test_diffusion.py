import numpy as np
import pandas as pd
import pytest
import torch

from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion, from_checkpoint
from mrdiff.diffusion.schedule import NoiseSchedule
from mrdiff.diffusion.spline import (
    acceleration_smoother,
    bspline_basis,
    fit_control_points,
    greville_abscissae,
)
from mrdiff.diffusion.training import train_diffusion, trajectory_array
from mrdiff.diffusion.unet import TemporalUnet, check_horizon
from mrdiff.rl.trajectories import to_table


def test_linear_schedule_against_a_hand_computation():
    # 256 steps: DDPM's 1e-4 .. 0.02 over 1000 steps scaled by 1000 / 256.
    s = NoiseSchedule(256, "linear")
    assert s.betas[0].item() == pytest.approx(1e-4 * 1000 / 256, rel=1e-6)
    assert s.betas[-1].item() == pytest.approx(0.02 * 1000 / 256, rel=1e-6)
    assert NoiseSchedule(4, "linear").betas.max().item() == pytest.approx(0.999)
    s = NoiseSchedule(1000, "linear")
    b = np.linspace(1e-4, 0.02, 1000)
    abar = np.cumprod(1 - b)
    for t in (0, 1, 10, 500, 999):
        assert s.alphas_cumprod[t].item() == pytest.approx(abar[t], rel=1e-5)
    # Posterior variance beta_t (1 - abar_t-1) / (1 - abar_t), zero at t = 0.
    assert s.posterior_variance[0].item() == 0.0
    expected = b[1] * (1 - abar[0]) / (1 - abar[1])
    assert s.posterior_variance[1].item() == pytest.approx(expected, rel=1e-5)
    expected = b[500] * (1 - abar[499]) / (1 - abar[500])
    assert s.posterior_variance[500].item() == pytest.approx(expected, rel=1e-5)


def test_cosine_schedule_is_float32_and_monotone():
    s = NoiseSchedule(256, "cosine")
    assert s.betas.dtype == torch.float32 and len(s.betas) == 256
    assert (s.alphas_cumprod[1:] < s.alphas_cumprod[:-1]).all()
    assert s.alphas_cumprod[-1] < 1e-3 < s.alphas_cumprod[0]
    with pytest.raises(ValueError, match="accepted: 'linear', 'cosine'"):
        NoiseSchedule(8, "quadratic")


def test_q_sample_has_the_forward_marginal_statistics():
    s = NoiseSchedule(256)
    x0 = torch.full((20_000, 1), 0.8)
    t = torch.full((20_000,), 100)
    x_t = s.q_sample(x0, t, torch.randn(20_000, 1, generator=torch.Generator().manual_seed(0)))
    abar = s.alphas_cumprod[100].item()
    assert x_t.mean().item() == pytest.approx(0.8 * abar**0.5, abs=0.02)
    assert x_t.var().item() == pytest.approx(1 - abar, rel=0.05)


def test_reverse_mean_is_the_papers_equation_and_guidance_adds_sigma_times_gradient():
    s = NoiseSchedule(16, "linear")
    x_t, eps, t = torch.randn(3, 5, 2), torch.randn(3, 5, 2), 7
    out = s.step(eps, t, x_t, noise=torch.zeros_like(x_t))
    alpha, abar = s.alphas[t], s.alphas_cumprod[t]
    paper = (x_t - (1 - alpha) / (1 - abar).sqrt() * eps) / alpha.sqrt()
    torch.testing.assert_close(out.mean, paper, rtol=1e-4, atol=1e-5)
    gradient = torch.randn_like(x_t)
    guided = s.step(eps, t, x_t, noise=torch.zeros_like(x_t), guide_gradient=gradient)
    torch.testing.assert_close(
        guided.mean, paper + s.posterior_variance[t] * gradient, rtol=1e-4, atol=1e-5
    )


def test_unet_shapes_and_horizon_errors():
    net = TemporalUnet(horizon=176, state_dim=4, cond_dim=4, dim=8, dim_mults=(1, 2, 4))
    out = net(torch.randn(2, 176, 4), torch.tensor([0, 255]), torch.randn(2, 4))
    assert out.shape == (2, 176, 4)
    with pytest.raises(ValueError, match="horizon 175 cannot go through a U-Net with 3 levels"):
        TemporalUnet(horizon=175, state_dim=4, cond_dim=4, dim_mults=(1, 2, 4))
    with pytest.raises(ValueError, match="multiple of 8"):
        check_horizon(20, (1, 2, 4, 8))
    with pytest.raises(ValueError, match="expected x of shape"):
        net(torch.randn(2, 176, 3), torch.tensor([0, 1]), torch.randn(2, 4))


def _toy_table(n: int = 8, horizon: int = 16) -> pd.DataFrame:
    """Straight runs from (-10, y) to (-6, y) at rest at both ends."""
    rng = np.random.default_rng(0)
    states = np.zeros((n, horizon, 5))
    y = rng.uniform(-12, -8, n)
    states[:, :, 0] = np.linspace(-10, -6, horizon)
    states[:, :, 1] = y[:, None]
    states[:, 1:-1, 3] = 4 / (horizon - 1) / 0.14
    pairs = np.stack([np.full(n, -10.0), y, np.full(n, -6.0), y], axis=1)
    return to_table(states, pairs)


TINY = DiffusionConfig(
    knots=0,
    n_steps=32,
    dim=32,
    dim_mults=(1, 2),
    epochs=300,
    batch_size=32,
    learning_rate=3e-3,
    ema_decay=0.0,
    torch_threads=1,
)


@pytest.fixture(scope="module")
def tiny_model():
    return train_diffusion(_toy_table(32), TINY)


def test_training_overfits_a_tiny_dataset(tiny_model):
    model, info = tiny_model
    assert info["steps"] == 300
    # The epsilon loss on the training set at fixed noise levels t >= 8 (the lowest ones
    # are dominated by the irreducible difficulty of seeing tiny noise), against the same
    # network before training (same seed, same initialisation).
    torch.manual_seed(TINY.seed)
    untrained = TrajectoryDiffusion(TINY, 16, model.low, model.high)
    states, pairs = trajectory_array(_toy_table(32), TINY.columns)
    x0 = model.normalise(torch.as_tensor(states)).repeat(24, 1, 1)
    pairs = torch.as_tensor(pairs).repeat(24, 1)
    cond = model.condition(pairs[:, :2], pairs[:, 2:])
    t = torch.arange(8, 32).repeat_interleave(32)
    with torch.no_grad():
        before, after = (
            m.loss(x0, cond, torch.Generator().manual_seed(0), t=t).item()
            for m in (untrained, model)
        )
    assert after < before / 10


def test_inpainting_holds_after_every_step_and_endpoints_are_exact(tiny_model):
    model, _ = tiny_model
    starts = torch.tensor([[-10.0, -9.0], [-10.0, -11.0]])
    goals = torch.tensor([[-6.0, -9.0], [-6.0, -11.0]])
    seen = []

    def spy(x, t):
        seen.append((t, model.unnormalise(x[:, 0])[:, :2], model.unnormalise(x[:, -1])[:, :2]))
        return torch.zeros_like(x)

    plans = model.sample(starts, goals, seed=0, guide=spy)
    assert [t for t, *_ in seen] == list(reversed(range(32)))
    for _, first, last in seen:
        torch.testing.assert_close(first, starts, atol=1e-4, rtol=0)
        torch.testing.assert_close(last, goals, atol=1e-4, rtol=0)
    assert torch.equal(plans[:, 0, :2], starts) and torch.equal(plans[:, -1, :2], goals)
    assert torch.equal(plans[:, 0, 2:], torch.zeros(2, 2))
    ddim = model.sample(starts, goals, seed=0, method="ddim", ddim_steps=8)
    assert torch.equal(ddim[:, -1, :2], goals)


def test_seeded_sampling_is_reproducible_and_noise_can_be_shared(tiny_model):
    model, _ = tiny_model
    starts, goals = torch.tensor([[-10.0, -10.0]]), torch.tensor([[-6.0, -10.0]])
    a = model.sample(starts, goals, seed=3)
    torch.testing.assert_close(a, model.sample(starts, goals, seed=3))
    assert not torch.allclose(a, model.sample(starts, goals, seed=4))
    noise = torch.randn(1, 16, 4)
    torch.testing.assert_close(
        model.sample(starts, goals, seed=1, initial_noise=noise),
        model.sample(starts, goals, seed=1, initial_noise=noise.clone()),
    )
    with pytest.raises(ValueError, match="initial_noise must be"):
        model.sample(starts, goals, initial_noise=torch.randn(1, 8, 4))


def test_checkpoint_round_trip_and_mismatch_errors(tiny_model, tmp_path):
    model, _ = tiny_model
    torch.save(model.checkpoint(), tmp_path / "ckpt.pt")
    stored = torch.load(tmp_path / "ckpt.pt", weights_only=True)
    again = from_checkpoint(stored, horizon=16, state_dim=4)
    starts, goals = torch.tensor([[-10.0, -10.0]]), torch.tensor([[-6.0, -10.0]])
    torch.testing.assert_close(
        again.sample(starts, goals, seed=0), model.sample(starts, goals, seed=0)
    )
    with pytest.raises(ValueError, match="generates horizon 16, but horizon 176 was asked for"):
        from_checkpoint(stored, horizon=176)
    with pytest.raises(ValueError, match="generates 4 state dims"):
        from_checkpoint(stored, state_dim=5)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="schedule must be 'linear' or 'cosine'"):
        DiffusionConfig(schedule="sigmoid")
    with pytest.raises(ValueError, match="columns must start with 'x', 'y'"):
        DiffusionConfig(columns=("vx", "vy"))
    with pytest.raises(ValueError, match="prediction must be 'epsilon', 'sample' or 'v', got 'x0'"):
        DiffusionConfig(prediction="x0")


def _trained_on_toy(prediction: str):
    """A tiny model trained to convergence on the toy table, with its loss curves."""
    config = DiffusionConfig(
        knots=0,
        n_steps=16,
        dim=8,
        dim_mults=(1, 2),
        epochs=100,
        learning_rate=3e-3,
        prediction=prediction,
        smoothing=0.0,  # the network's own prediction, for the round trips below
        torch_threads=1,
    )
    return train_diffusion(_toy_table(16), config)


def test_sample_prediction_trains_and_its_noise_round_trips():
    model, info = _trained_on_toy("sample")
    assert info["epoch_loss"][-1] < info["epoch_loss"][0] / 3
    x, cond = torch.randn(3, 16, 4), torch.randn(3, 4)
    t = torch.tensor([0, 7, 15])
    with torch.no_grad():
        predicted = model.model(x, t, cond)
        eps = model.predict_noise(x, t, cond)
    # The eps the sampler uses gives back exactly the predicted clean trajectory.
    torch.testing.assert_close(model.schedule.predict_x0(x, t, eps), predicted, atol=1e-4, rtol=0)
    plans = model.sample(torch.tensor([[-10.0, -9.0]]), torch.tensor([[-6.0, -9.0]]), seed=0)
    assert plans[0, 0, :2].tolist() == [-10.0, -9.0] and plans[0, -1, :2].tolist() == [-6.0, -9.0]


def test_v_prediction_trains_and_its_noise_and_target_round_trip():
    model, info = _trained_on_toy("v")
    # v keeps more of the noise than the sample does, so its loss floor is higher.
    assert info["epoch_loss"][-1] < info["epoch_loss"][0] / 2.5
    x, cond = torch.randn(3, 16, 4), torch.randn(3, 4)
    t = torch.tensor([0, 7, 15])
    s = model.schedule
    with torch.no_grad():
        v = model.model(x, t, cond)
        eps = model.predict_noise(x, t, cond)
    a, b = s.sqrt_abar[t][:, None, None], s.sqrt_one_minus_abar[t][:, None, None]
    # v = a eps - b tau_0 with x_t = a tau_0 + b eps, so tau_0 = a x_t - b v and eps = a v + b x_t.
    torch.testing.assert_close(s.predict_x0(x, t, eps), a * x - b * v, atol=1e-4, rtol=0)
    torch.testing.assert_close(eps, a * v + b * x, atol=1e-6, rtol=0)
    # The loss's target is that v: a network that outputs it exactly has zero loss.
    states, _ = trajectory_array(_toy_table(16), model.config.columns)
    x0 = model.normalise(torch.tensor(states[:3]))
    noise = torch.randn(x0.shape, generator=torch.Generator().manual_seed(1))
    target = a * noise - b * x0
    model.model.forward = lambda x_t, tt, c: target  # the ideal network
    loss = model.loss(x0, cond, torch.Generator().manual_seed(1), t=t)
    assert loss.item() < 1e-10


def test_bspline_basis_is_a_partition_of_unity_that_reproduces_cubics():
    basis = bspline_basis(8, 40)
    assert basis.shape == (40, 8) and (basis >= 0).all()
    torch.testing.assert_close(basis.sum(dim=1), torch.ones(40))
    # Clamped: the first and last states are the first and last control points.
    assert basis[0].tolist() == [1.0] + [0.0] * 7 and basis[-1].tolist() == [0.0] * 7 + [1.0]
    # A cubic B-spline represents any cubic in time exactly, so the fit has no residual.
    u = torch.linspace(0, 1, 40)
    cubic = torch.stack([3 * u**3 - 2 * u + 1, -(u**2) + 4 * u], dim=-1)[None]
    fitted = basis @ fit_control_points(basis, cubic)
    torch.testing.assert_close(fitted, cubic, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="at least 4 control points, got knots = 3"):
        bspline_basis(3, 40)


def test_knots_model_generates_smooth_states_with_exact_ends_and_guide_gradients():
    config = DiffusionConfig(
        knots=8, n_steps=16, dim=8, dim_mults=(1, 2), epochs=100, learning_rate=3e-3,
        torch_threads=1,
    )  # fmt: skip
    assert config.columns == ("x", "y")  # a spline of positions
    model, info = train_diffusion(_toy_table(16, horizon=40), config)
    assert (model.length, model.horizon) == (8, 40)
    assert info["epoch_loss"][-1] < info["epoch_loss"][0] / 3
    plans = model.sample(torch.tensor([[-10.0, -9.0]]), torch.tensor([[-6.0, -9.0]]), seed=0)
    assert plans.shape == (1, 40, 2)
    assert plans[0, 0].tolist() == [-10.0, -9.0] and plans[0, -1].tolist() == [-6.0, -9.0]
    # The states are the spline of the control points: a guide's gradient on a state reaches
    # the control points through the basis (d state_t / d c_k = B[t, k] * scale).
    x = torch.zeros(1, 8, 2, requires_grad=True)
    model.states(x)[0, 20, 0].backward()
    scale = (model.high - model.low)[0] / 2
    torch.testing.assert_close(x.grad[0, :, 0], model.basis[20] * scale)
    again = from_checkpoint(model.checkpoint())
    assert again.length == 8 and again.config.columns == ("x", "y")
    with pytest.raises(ValueError, match=r"knots = 8 generates positions only"):
        DiffusionConfig(knots=8, columns=("x", "y", "vx", "vy"))
    with pytest.raises(ValueError, match="knots must be 0 .off. or >= 4"):
        DiffusionConfig(knots=2)


def test_greville_line_is_constant_velocity():
    times = greville_abscissae(8)
    assert times[0] == 0 and times[-1] == 1 and (times.diff() > 0).all()
    # Control points a + b * times make the spline a + b u: evenly spaced states.
    torch.testing.assert_close(bspline_basis(8, 40) @ times, torch.linspace(0, 1, 40))


def test_acceleration_smoother_keeps_the_ends_and_minimises_its_objective():
    basis, tau = bspline_basis(8, 40), 50.0
    smoother = acceleration_smoother(basis, tau, start_points=2, goal_points=1)
    eye = torch.eye(8)
    # The fixed rows (two at the start, one at the goal) are kept as they are.
    torch.testing.assert_close(smoother[[0, 1, 7]], eye[[0, 1, 7]])
    # A plan of constant velocity has no acceleration: it is its own minimiser.
    line = torch.stack([2 + 3 * greville_abscissae(8), -1 - greville_abscissae(8)], dim=-1)
    torch.testing.assert_close(smoother @ line, line, atol=1e-5, rtol=0)
    # Optimality on the free rows: (q - p) + tau A_f'(A q) = 0, A the states' second
    # differences (the objective's gradient there).
    p = torch.randn(8, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    q = smoother.double() @ p
    b = basis.double()
    accel = b[2:] - 2 * b[1:-1] + b[:-2]
    gradient = (q - p) + tau * accel.T @ (accel @ q)
    torch.testing.assert_close(
        gradient[2:7], torch.zeros(5, 2, dtype=torch.float64), atol=1e-4, rtol=0
    )
    assert (accel @ q).square().sum() < (accel @ p).square().sum()
    torch.testing.assert_close(acceleration_smoother(basis, 0.0), eye)
    with pytest.raises(ValueError, match="tau must be >= 0, got -1"):
        acceleration_smoother(basis, -1.0)
    with pytest.raises(ValueError, match="4 \\+ 4 fixed control points leave none of 8 free"):
        acceleration_smoother(basis, 1.0, start_points=4, goal_points=4)


def _spline_model(**fields) -> TrajectoryDiffusion:
    fields = {"smoothing": 0.0, **fields}
    config = DiffusionConfig(knots=8, n_steps=16, dim=8, dim_mults=(1, 2), **fields)
    return TrajectoryDiffusion(config, 40, torch.tensor([-15.0, -15.0]), torch.tensor([15.0, 15.0]))


def test_smoothing_shapes_every_predicted_clean_plan_ends_inpainted():
    model = _spline_model(smoothing=50.0)
    x, t = torch.randn(3, 8, 2), torch.tensor([0, 7, 15])
    cond, out = torch.rand(3, 4) * 2 - 1, torch.randn(3, 8, 2)
    model.model.forward = lambda x_t, tt, c: out
    with torch.no_grad():
        x0 = model.schedule.predict_x0(x, t, model.predict_noise(x, t, cond))
    # The smoother sees the inpainted ends, not the network's (unused) output there.
    expected = acceleration_smoother(model.basis, 50.0, start_points=2) @ model.inpaint(out, cond)
    torch.testing.assert_close(x0, expected, atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="smoothing must be >= 0, got -1"):
        DiffusionConfig(smoothing=-1.0)


def test_line_residual_predicts_the_offset_from_the_constant_speed_line():
    model = _spline_model(line_residual=True)
    starts, goals = torch.tensor([[-10.0, -9.0]]), torch.tensor([[-4.0, -6.0]])
    cond = model.condition(starts, goals)
    # A network that predicts no offset predicts the straight line, at constant speed (before
    # the start rows are inpainted at rest).
    model.model.forward = lambda x_t, tt, c: torch.zeros(len(x_t), 8, 2)
    x, t = torch.randn(1, 8, 2), torch.tensor([3])
    with torch.no_grad():
        x0 = model.schedule.predict_x0(x, t, model.predict_noise(x, t, cond))
    states = model.states(x0)[0]
    u = torch.linspace(0, 1, 40)[:, None]
    torch.testing.assert_close(states, starts + u * (goals - starts), atol=1e-3, rtol=0)
    # The loss's target is the offset: a network that outputs it exactly has zero loss, one
    # that outputs the plan itself does not.
    x0 = model.inpaint(torch.rand(1, 8, 2) * 2 - 1, cond)
    for output, zero_loss in ((x0 - model.line(cond), True), (x0, False)):
        model.model.forward = lambda x_t, tt, c, output=output: output
        assert (model.loss(x0, cond, t=t).item() < 1e-10) == zero_loss
    with pytest.raises(ValueError, match="line_residual needs a spline .knots > 0. and"):
        DiffusionConfig(line_residual=True, prediction="v")
