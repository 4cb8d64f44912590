import numpy as np
import pytest
import torch
from pettingzoo.test import parallel_api_test, parallel_seed_test

from mrdiff.envs import formation_v0
from mrdiff.envs.formation import PAPER_OFFSETS, FormationVecEnv
from mrdiff.joint_state import GOAL_SCALE, SPEED_SCALE, block_dim, joint_state


def test_pettingzoo_api_and_seed_tests_pass():
    parallel_api_test(formation_v0.parallel_env(n_agents=4), num_cycles=60)
    parallel_seed_test(lambda: formation_v0.parallel_env(n_agents=4))


def test_spaces_and_agents():
    env = formation_v0.parallel_env(n_agents=3)
    obs, _ = env.reset(seed=0)
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2"]
    assert set(obs) == set(env.agents)
    assert env.state().shape == env.state_space.shape == (3 * block_dim(3),)
    assert env.observation_space("robot_0") is env.observation_space("robot_0")  # cached


def test_joint_state_by_hand_for_two_robots():
    positions = torch.tensor([[0.0, 0.0], [2.0, 0.0]])
    velocities = torch.tensor([[3.0, 0.0], [0.0, -1.5]])
    target = torch.tensor([10.0, 0.0])
    offsets = torch.tensor([[-1.0, 0.0], [1.0, 0.0]])
    state = joint_state(positions, velocities, target, offsets)
    # centroid (1, 0): robot 0 error (0 - 1) - (-1) = 0; to goal (9, 0) / 10.
    expected0 = [0.0, 0.0, 9.0 / GOAL_SCALE, 0.0, 1.0, 0.0, 2.0, 0.0]
    expected1 = [0.0, 0.0, 9.0 / GOAL_SCALE, 0.0, 0.0, -1.5 / SPEED_SCALE, -2.0, 0.0]
    torch.testing.assert_close(state, torch.tensor(expected0 + expected1))


def test_joint_state_is_differentiable_and_batched():
    positions = torch.randn(5, 7, 4, 2, requires_grad=True)
    velocities = torch.randn(5, 7, 4, 2)
    state = joint_state(positions, velocities, torch.zeros(5, 7, 2), torch.tensor(PAPER_OFFSETS))
    assert state.shape == (5, 7, 4 * block_dim(4))
    state.square().sum().backward()
    assert torch.isfinite(positions.grad).all() and positions.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="offsets must be"):
        joint_state(positions, velocities, torch.zeros(2), torch.zeros(3, 2))


def test_state_is_the_joint_state_of_the_rollout_positions_and_velocities():
    env = FormationVecEnv(3)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(5):
        _, state, *_ = env.step(rng.uniform(-1, 1, (3, 4, 2)))
    s = env.sim.states()
    rebuilt = joint_state(
        torch.from_numpy(s[..., :2]),
        torch.from_numpy(s[..., 3:5]),
        torch.from_numpy(env.targets),
        torch.from_numpy(env.offsets),
    )
    np.testing.assert_allclose(state, rebuilt.numpy(), rtol=1e-6, atol=1e-6)


def test_local_observation_is_the_block_in_the_robot_frame():
    env = formation_v0.parallel_env()
    poses = np.array([[0.0, 0.0, np.pi / 2], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [3.0, 3.0, 0.0]])
    obs, _ = env.reset(seed=0, options={"poses": poses, "target": [10.0, 0.0]})
    block = env.state()[: block_dim(4)]
    # Robot 0 faces +y, so a world vector (x, y) reads (y, -x) in its frame.
    np.testing.assert_allclose(obs["robot_0"][0:2], [block[1], -block[0]], atol=1e-5)
    np.testing.assert_allclose(obs["robot_0"][6:8], [0.0, -3.0], atol=1e-3)  # robot 1 at +x


def test_proximity_penalty_counts_close_pairs():
    poses = np.array([[[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 0.0]]])
    options = {"poses": poses, "targets": [[20.0, 20.0]]}
    rewards = []
    for weight in (0.0, 0.5):
        env = FormationVecEnv(1, proximity_weight=weight)
        env.reset(seed=0, options=options)
        rewards.append(env.step(np.zeros((1, 4, 2)))[2][0])
    # One pair (robots 0 and 1, 0.4 m < 0.508 m) is close; nothing else differs.
    assert rewards[0] - rewards[1] == pytest.approx(0.5, abs=1e-9)


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="offsets must be 4 pairs"):
        formation_v0.parallel_env(offsets=((1.0, 0.0),))
    with pytest.raises(ValueError, match="unknown formation options"):
        formation_v0.parallel_env(n_robots=4)
    with pytest.raises(ValueError, match="unknown reset options"):
        FormationVecEnv(1).reset(options={"pose": 1})
