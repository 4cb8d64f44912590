import numpy as np
import pytest
import torch

from mrdiff.rl.maze_policy import MazePolicyConfig, policy_from_state, train_maze_policy
from mrdiff.rl.ppo import ActorCritic, PPOConfig, RowStep, gae, normalised_advantages, train_ppo


def test_gae_matches_a_hand_computation():
    # One row, three steps, gamma 0.5, lambda 0.5; the episode terminates at step 1 and a
    # new one runs steps 2 (truncated, bootstrapped from V(final) = 4).
    rewards = np.array([[1.0], [2.0], [3.0]])
    values = np.array([[0.5], [1.0], [2.0]])
    next_values = np.array([[1.0], [9.0], [4.0]])  # 9 is ignored: step 1 terminated
    terminated = np.array([[0.0], [1.0], [0.0]])
    done = np.array([[0.0], [1.0], [1.0]])
    adv, ret = gae(rewards, values, next_values, terminated, done, gamma=0.5, lam=0.5)
    d2 = 3.0 + 0.5 * 4.0 - 2.0  # 3
    d1 = 2.0 - 1.0  # 1 (no bootstrap after termination)
    d0 = 1.0 + 0.5 * 1.0 - 0.5  # 1
    a1 = d1  # the recursion is cut at the episode end
    a0 = d0 + 0.25 * a1
    np.testing.assert_allclose(adv[:, 0], [a0, a1, d2])
    np.testing.assert_allclose(ret, adv + values)


def test_gae_with_lambda_one_and_no_ends_is_discounted_return_minus_value():
    rng = np.random.default_rng(0)
    rewards, values = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    next_values = np.vstack([values[1:], rng.normal(size=(1, 3))])
    zeros = np.zeros((5, 3))
    adv, _ = gae(rewards, values, next_values, zeros, zeros, gamma=0.9, lam=1.0)
    discounted = sum(0.9**k * rewards[k] for k in range(5)) + 0.9**5 * next_values[-1]
    np.testing.assert_allclose(adv[0], discounted - values[0])


class _Target:
    """A one-step bandit: reward -|a - 0.7|^2 on both action dims; an episode per step."""

    num_rows, obs_dim, critic_dim, act_dim = 16, 3, 2, 2

    def reset(self, seed):
        return np.ones((16, 3), np.float32), np.zeros((16, 2), np.float32)

    def step(self, actions):
        reward = -np.square(np.clip(actions, -1, 1) - 0.7).sum(-1)
        done = np.ones(16, dtype=bool)
        obs, critic = self.reset(0)
        episodes = [{"return": r, "length": 1, "success": r > -0.05} for r in reward]
        return RowStep(obs, critic, reward, done, ~done, critic, episodes)


def test_ppo_learns_a_bandit_and_logs_every_update():
    logged = []
    config = PPOConfig(total_steps=16 * 8 * 40, num_steps=8, learning_rate=3e-3, hidden=16)
    agent, summary = train_ppo(_Target(), config, lambda step, m: logged.append((step, m)))
    assert agent.critic_dim == 2  # the critic has its own input
    mean = agent.act(torch.ones(1, 3), deterministic=True)[0].detach().numpy()
    np.testing.assert_allclose(mean, [0.7, 0.7], atol=0.15)
    assert len(logged) == 40 and logged[-1][0] == summary["global_step"] == 16 * 8 * 40
    assert {"rolling_success", "policy_loss", "value_loss", "entropy"} <= set(logged[-1][1])
    assert logged[-1][1]["rolling_success"] > logged[0][1]["rolling_success"]


def test_seeded_training_is_reproducible():
    config = PPOConfig(total_steps=16 * 8 * 3, num_steps=8, hidden=8, seed=3)
    first, _ = train_ppo(_Target(), config)
    second, _ = train_ppo(_Target(), config)
    for a, b in zip(first.state_dict().values(), second.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)


def test_a_separately_clipped_actor_does_not_feel_the_critics_gradient():
    # In the bandit every row has the same critic input, so the normalised advantages do not
    # depend on V: clipped apart, the actor's steps ignore how large the value loss is.
    def actor_after(vf_coef: float, clip_separately: bool) -> list[torch.Tensor]:
        config = PPOConfig(
            total_steps=16 * 8 * 4,
            num_steps=8,
            hidden=8,
            vf_coef=vf_coef,
            clip_separately=clip_separately,
        )
        agent, _ = train_ppo(_Target(), config)
        return [p.detach().clone() for p in (*agent.actor_mean.parameters(), agent.actor_log_std)]

    for a, b in zip(actor_after(0.5, True), actor_after(500.0, True), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    shared = zip(actor_after(0.5, False), actor_after(500.0, False), strict=True)
    assert any(not torch.equal(a, b) for a, b in shared)


def test_advantages_are_normalised_within_each_group():
    advantages = torch.tensor([1.0, 3.0, 10.0, 20.0, 30.0])
    groups = torch.tensor([2, 2, 5, 5, 5])
    out = normalised_advantages(advantages, groups)
    # By hand: group 2 has mean 2 and std sqrt(2), group 5 mean 20 and std 10.
    expected = [-1 / np.sqrt(2), 1 / np.sqrt(2), -1.0, 0.0, 1.0]
    np.testing.assert_allclose(out.numpy(), expected, rtol=1e-6)
    # One group: the batch's own normalisation, to the bit; so is no grouping.
    whole = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    assert torch.equal(normalised_advantages(advantages, torch.zeros(5, dtype=torch.long)), whole)
    assert torch.equal(normalised_advantages(advantages), whole)


def test_truncated_rows_bootstrap_from_the_final_state():
    class Truncating(_Target):
        def step(self, actions):
            step = super().step(actions)
            step.terminated[:] = False
            step.truncated[:] = True
            step.final_critic_obs = np.full((16, 2), 5.0, np.float32)
            return step

    seen = []

    class Spy(ActorCritic):
        def value(self, critic_obs):
            seen.append(critic_obs.clone())
            return super().value(critic_obs)

    agent = Spy(3, 2, 2, hidden=8)
    train_ppo(Truncating(), PPOConfig(total_steps=16, num_steps=1, hidden=8), agent=agent)
    assert any(bool((c == 5.0).all()) for c in seen)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="num_steps must be >= 1"):
        PPOConfig(num_steps=0)
    with pytest.raises(ValueError, match="gamma must be in"):
        PPOConfig(gamma=1.5)


def test_maze_policy_round_trips_through_a_weights_only_checkpoint(tmp_path):
    config = MazePolicyConfig(
        ppo=PPOConfig(total_steps=8 * 16 * 2, num_steps=16, hidden=16), num_envs=8, eval_pairs=8
    )
    stored = train_maze_policy(config)
    torch.save(stored, tmp_path / "policy.pt")
    loaded = torch.load(tmp_path / "policy.pt", weights_only=True)
    agent, restored = policy_from_state(loaded)
    assert restored == config
    assert 0.0 <= loaded["held_out_success"] <= 1.0
    assert len(loaded["curve"]["rolling_success"]) == 2
    obs = torch.zeros(1, config.env.obs_dim)
    original, _ = policy_from_state(stored)
    torch.testing.assert_close(
        agent.act(obs, deterministic=True), original.act(obs, deterministic=True)
    )
