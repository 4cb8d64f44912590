"""MAPPO on the formation env: the row adapter, training, the critic module and V(X)."""

import dataclasses

import numpy as np
import pytest
import torch

from mrdiff.critics.joint import (
    Critic,
    critic_from_state,
    drifted_pairs,
    finite_difference_velocities,
    overlap_preference,
    separation_rates,
    trajectory_value,
    value_field,
)
from mrdiff.envs.formation import PAPER_OFFSETS, FormationConfig, FormationVecEnv
from mrdiff.joint_state import joint_state, joint_state_dim
from mrdiff.rl.mappo import (
    FormationRows,
    MappoConfig,
    evaluate_formation,
    mappo_config_from_dict,
    policy_from_state,
    train_mappo,
)

pytestmark = pytest.mark.slow

OFFSETS = np.asarray(PAPER_OFFSETS)
PAPER = dataclasses.replace(MappoConfig(), critic="joint")  # the set critic: test_set_critic
# A small budget (~20 s here): enough for the critic to learn that formation pays.
SMALL = dataclasses.replace(
    PAPER,
    env=dataclasses.replace(PAPER.env, max_steps=100),
    ppo=dataclasses.replace(PAPER.ppo, total_steps=32 * 4 * 64 * 24),
    num_envs=32,
    eval_episodes=8,
)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The SMALL run: stored dict (after a weights_only round trip) and the logged metrics."""
    logged = []
    stored = train_mappo(SMALL, lambda step, metrics: logged.append((step, metrics)))
    path = tmp_path_factory.mktemp("mappo") / "critic.pt"
    torch.save(stored, path)
    return torch.load(path, weights_only=True), logged


def test_rows_contract():
    vec = FormationVecEnv(3, FormationConfig(max_steps=2))
    rows = FormationRows(vec)
    n = vec.n_agents
    assert (rows.num_rows, rows.obs_dim) == (3 * n, vec.config.obs_dim + n)
    assert (rows.critic_dim, rows.act_dim) == (joint_state_dim(n), 2)
    actor, critic = rows.reset(seed=0)
    assert actor.shape == (12, rows.obs_dim) and critic.shape == (12, rows.critic_dim)
    # Row copy * N + agent: its local observation, then its one-hot id.
    obs = vec._observe()
    np.testing.assert_array_equal(actor[5, : vec.config.obs_dim], obs[1, 1])
    np.testing.assert_array_equal(actor[5, vec.config.obs_dim :], np.eye(n)[1])
    # Every agent of a copy sees the same joint state: one V per joint state.
    np.testing.assert_array_equal(critic.reshape(3, n, -1), np.repeat(vec.state()[:, None], n, 1))

    first = rows.step(np.zeros((12, 2)))
    assert first.reward.shape == first.terminated.shape == (12,) and not first.episodes
    np.testing.assert_array_equal(
        first.reward.reshape(3, n), np.repeat(first.reward[::n, None], n, 1)
    )
    ended = rows.step(np.zeros((12, 2)))  # max_steps = 2: every copy truncates here
    assert ended.truncated.all() and len(ended.episodes) == 3 == len(rows.recent)
    assert len(ended.episodes[0]["goal_distance"]) == n
    # The bootstrap input is the state each episode ended in, not the reset state after it.
    assert not np.allclose(ended.final_critic_obs, ended.critic_obs)
    np.testing.assert_array_equal(ended.final_critic_obs[::n], ended.final_critic_obs[n - 1 :: n])


def test_training_logs_formation_distances_and_stores_a_loadable_dict(trained):
    stored, logged = trained
    updates = SMALL.ppo.total_steps // (SMALL.num_envs * 4 * SMALL.ppo.num_steps)
    assert len(logged) == len(stored["curves"]["step"]) == updates
    keys = {f"formation_distance_robot_{i}" for i in range(4)}
    keys |= {"formation_error", "rolling_success", "episode_return", "policy_loss", "value_loss"}
    assert keys <= set(logged[-1][1])
    distances = np.asarray(stored["curves"]["formation_distance"])
    assert distances.shape == (updates, 4) and np.isfinite(distances[-1]).all()
    # The team has learnt to close in on its formation targets.
    assert distances[-1].mean() < distances[np.isfinite(distances).all(1)][0].mean()
    assert mappo_config_from_dict(stored["config"]) == SMALL
    agent, config = policy_from_state(stored)
    assert config == SMALL and agent.obs_dim == SMALL.env.obs_dim + 4
    evaluation = stored["evaluation"]
    assert 0 <= evaluation["success_rate"] <= 1 and evaluation["formation_error"] >= 0
    assert len(evaluation["trace"][0][0]) == 4


def test_critic_module_is_the_trained_critic(trained):
    stored, _ = trained
    agent, _ = policy_from_state(stored)
    critic = critic_from_state(stored)
    states = torch.randn(64, critic.state_dim)
    torch.testing.assert_close(critic(states), agent.value(states))
    with pytest.raises(ValueError, match="joint state must be"):
        critic(torch.zeros(3, critic.state_dim + 1))


def test_rollout_joint_state_equals_env_state_and_feeds_the_critic(trained):
    stored, _ = trained
    agent, config = policy_from_state(stored)
    critic = critic_from_state(stored)
    vec = FormationVecEnv(4, config.env)
    rows = FormationRows(vec)
    obs, critic_obs = rows.reset(seed=1)
    for _ in range(6):
        with torch.no_grad():
            action = agent.act(torch.as_tensor(obs)).numpy()
        step = rows.step(action)
        obs, critic_obs = step.obs, step.critic_obs
        s = vec.sim.states()
        positions, velocities = torch.from_numpy(s[..., :2]), torch.from_numpy(s[..., 3:5])
        target, offsets = torch.from_numpy(vec.targets), torch.from_numpy(vec.offsets)
        rebuilt = joint_state(positions, velocities, target, offsets)
        np.testing.assert_allclose(vec.state(), rebuilt.numpy(), rtol=1e-6, atol=1e-6)
        # ... and it is what every row of the copy hands the critic.
        np.testing.assert_allclose(critic_obs[:: vec.n_agents], rebuilt.numpy(), atol=1e-6)
        with torch.no_grad():
            np.testing.assert_allclose(
                critic.state_value(positions, velocities, target, offsets).numpy(),
                agent.value(torch.as_tensor(critic_obs[:: vec.n_agents])).numpy(),
                rtol=1e-5,
                atol=1e-5,
            )


def test_critic_values_formation_above_overlap(trained):
    # 1,000 states in formation, each against its twin with two robots 0 to 0.3 m apart at
    # the midpoint of their places (mrdiff.critics.joint.overlap_pairs).
    critic = critic_from_state(trained[0])
    assert overlap_preference(critic, OFFSETS, count=1000, seed=0) >= 0.9


def test_value_gradient_is_finite_and_pushes_close_robots_apart(trained):
    critic = critic_from_state(trained[0])
    case = drifted_pairs(200, OFFSETS, np.random.default_rng(1), gap=0.3)
    positions = case["positions"].requires_grad_(True)
    offsets = torch.as_tensor(OFFSETS, dtype=torch.float32)
    value = critic.state_value(positions, case["velocities"], case["target"], offsets)
    (grad,) = torch.autograd.grad(value.sum(), positions)
    assert torch.isfinite(grad).all()
    rows, (i, j) = torch.arange(200), case["pair"].T
    apart = (positions[rows, i] - positions[rows, j]).detach()
    assert torch.allclose(apart.norm(dim=-1), torch.tensor(0.3), atol=1e-5)
    # Ascent on V separates the pair: d|p_i - p_j| / d(step) ~ (g_i - g_j) . (p_i - p_j) > 0,
    # and each robot's own component points away from the other. Measured on seeds 0 to 2
    # of SMALL: separation 0.97 to 1.0 of the cases, each component 0.91 to 1.0.
    away_i = (grad[rows, i] * apart).sum(-1)
    away_j = (grad[rows, j] * -apart).sum(-1)
    assert ((away_i + away_j) > 0).float().mean() >= 0.95
    assert (away_i > 0).float().mean() >= 0.85 and (away_j > 0).float().mean() >= 0.85
    # The library's summary (asset metadata) counts the same way.
    rates = separation_rates(critic, OFFSETS, count=200, seed=1)
    assert rates["finite"] and rates["separating"] == float(((away_i + away_j) > 0).float().mean())
    # Finite on a whole grid too, the field's other robots held fixed.
    field = value_field(critic, OFFSETS, 0, np.array([10.0, 0.0]), OFFSETS, cells=9)
    assert np.isfinite(field["grad"]).all() and field["value"].shape == (9, 9)


def test_finite_difference_velocities_are_exact_on_lines_and_parabolas():
    t = torch.arange(6, dtype=torch.float64)[:, None] * 0.14
    line = torch.cat([1.0 + 2.0 * t, -0.5 * t], dim=-1)
    torch.testing.assert_close(
        finite_difference_velocities(line, 0.14), torch.tensor([[2.0, -0.5]]).expand(6, 2).double()
    )
    parabola = torch.cat([t**2, t], dim=-1)
    velocity = finite_difference_velocities(parabola, 0.14)
    torch.testing.assert_close(velocity[1:-1, 0], 2 * t[1:-1, 0])  # central: exact inside
    with pytest.raises(ValueError, match="at least 2 states"):
        finite_difference_velocities(line[:1], 0.14)


def test_finite_difference_velocities_follow_the_simulated_ones(trained):
    agent, config = policy_from_state(trained[0])
    vec = FormationVecEnv(2, config.env)
    rows = FormationRows(vec)
    obs, _ = rows.reset(seed=3)
    states = [vec.sim.states()]
    for _ in range(30):
        with torch.no_grad():
            obs = rows.step(agent.act(torch.as_tensor(obs), deterministic=True).numpy()).obs
        states.append(vec.sim.states())
    s = torch.from_numpy(np.stack(states, axis=-2))  # [M, N, H, 5]
    estimated = finite_difference_velocities(s[..., :2], config.env.sim.control_period)
    error = (estimated - s[..., 3:5])[..., 1:-1, :].norm(dim=-1)
    assert error.median() < 0.1  # m/s (measured 0.01 to 0.02); the top speed is 3 m/s


def _random_critic(n: int = 4) -> Critic:
    torch.manual_seed(0)
    return Critic(n, hidden=16).double()


def test_trajectory_value_is_the_mean_of_the_state_values():
    critic = _random_critic()
    positions = torch.randn(3, 4, 7, 2, dtype=torch.float64) * 3
    target = torch.randn(3, 2, dtype=torch.float64) * 10
    offsets = torch.as_tensor(OFFSETS)
    velocities = finite_difference_velocities(positions, 0.14)
    per_step = torch.stack(
        [
            critic.state_value(positions[:, :, t], velocities[:, :, t], target, offsets)
            for t in range(7)
        ],
        dim=-1,
    )
    value = trajectory_value(critic, positions, target, offsets, 0.14)
    assert value.shape == (3,)
    torch.testing.assert_close(value, per_step.mean(-1))
    total = trajectory_value(critic, positions, target, offsets, 0.14, reduction="sum")
    torch.testing.assert_close(total, per_step.sum(-1))
    # One unbatched trajectory [N, H, 2] and a shared target [2] give a scalar.
    single = trajectory_value(critic, positions[0], target[0], offsets, 0.14)
    assert single.shape == () and torch.isclose(single, value[0])
    with pytest.raises(ValueError, match="reduction"):
        trajectory_value(critic, positions, target, offsets, reduction="max")
    with pytest.raises(ValueError, match=r"\[..., N, H, 2\]"):
        trajectory_value(critic, torch.zeros(4, 7, 5), target[0], offsets)
    with pytest.raises(ValueError, match="trained for 4 robots"):
        trajectory_value(critic, torch.zeros(3, 7, 2), target[0], offsets[:3])


def test_trajectory_value_gradient_matches_finite_differences():
    critic = _random_critic()
    positions = (torch.randn(2, 4, 5, 2, dtype=torch.float64) * 2).requires_grad_(True)
    target = torch.tensor([[8.0, 3.0], [-4.0, 9.0]], dtype=torch.float64)
    offsets = torch.as_tensor(OFFSETS)
    assert torch.autograd.gradcheck(
        lambda p: trajectory_value(critic, p, target, offsets, 0.14), (positions,)
    )


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="num_envs and eval_episodes"):
        MappoConfig(num_envs=0)
    default = MappoConfig()
    assert default.env.target_distance == (2.0, 35.0) and default.env.proximity_radius == 0.75
    assert dataclasses.replace(default, num_envs=8).num_envs == 8


def test_evaluation_records_a_trace_per_step(trained):
    agent, config = policy_from_state(trained[0])
    result = evaluate_formation(agent, config, episodes=2, record=2)
    assert len(result["trace"]) == 2
    assert all(len(trace) <= config.env.max_steps for trace in result["trace"])
    assert len(result["goal_distance"]) == 4
