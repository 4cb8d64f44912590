"""The set critic: any team size, order-free, padding-free, and its training rows."""

import dataclasses
import functools

import numpy as np
import pytest
import torch

from mrdiff.critics.joint import Critic, critic_from_state, trajectory_value
from mrdiff.critics.team import RBF_CENTRES, RBF_WIDTH, SetCritic
from mrdiff.envs.formation import FormationConfig, FormationVecEnv, grid_offsets
from mrdiff.joint_state import TEAM_FEATURES, joint_state, pad_team, team_state
from mrdiff.rl.mappo import (
    MappoConfig,
    TeamRows,
    evaluate_formation,
    mappo_config_from_dict,
    policy_from_state,
    train_mappo,
    training_phases,
)


def random_team(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    positions = torch.randn(n, 2, generator=g) * 2
    velocities = torch.randn(n, 2, generator=g)
    offsets = torch.randn(n, 2, generator=g)
    return positions, velocities, torch.tensor([3.0, -1.0]), offsets


@pytest.fixture(scope="module")
def critic():
    torch.manual_seed(0)
    return SetCritic(hidden=32).eval()


def test_value_is_invariant_to_the_order_of_the_robots(critic):
    positions, velocities, target, offsets = random_team(7)
    order = torch.tensor([3, 0, 6, 1, 5, 2, 4])
    value = critic.state_value(positions, velocities, target, offsets)
    permuted = critic.state_value(positions[order], velocities[order], target, offsets[order])
    torch.testing.assert_close(permuted, value, rtol=0, atol=1e-5)


def test_any_team_size_is_accepted_and_one_robot_is_refused(critic):
    for n in (2, 3, 4, 9, 16, 32):
        value = critic.state_value(*random_team(n, seed=n))
        assert value.shape == () and torch.isfinite(value)
    with pytest.raises(ValueError, match="at least 2 robots, got 1"):
        critic.state_value(*random_team(1))
    with pytest.raises(ValueError, match="at least 2 robots, got 1"):
        trajectory_value(critic, torch.zeros(1, 176, 2), torch.zeros(2), torch.zeros(1, 2))


def test_absent_robots_of_a_padded_team_change_nothing(critic):
    team = team_state(*random_team(5))
    padded = pad_team(team, 16)
    assert padded.shape == (16, TEAM_FEATURES) and padded[5:].abs().sum() == 0
    value = critic(team)
    torch.testing.assert_close(critic.net(padded.flatten())[0], value, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="cannot pad a team of 5 robots to 4"):
        pad_team(team, 4)


def test_the_neighbourhood_of_two_robots_by_hand(critic):
    # Robot 1 is 1.2 m east of robot 0 and drives towards it at 0.6 m/s (0.2 in team units).
    positions = torch.tensor([[0.0, 0.0], [1.2, 0.0]])
    velocities = torch.tensor([[0.0, 0.0], [-0.6, 0.0]])
    team = team_state(positions, velocities, torch.zeros(2), torch.zeros(2, 2))
    features = critic.net._neighbourhood(team[:, 6:8], team[:, 4:6], team[:, 8])
    basis = np.exp(-(((1.2 - np.array(RBF_CENTRES)) / RBF_WIDTH) ** 2))
    k = len(RBF_CENTRES)
    for robot, direction in ((0, 1.0), (1, -1.0)):
        row = features[robot].detach().numpy()
        np.testing.assert_allclose(row[:k], basis, atol=1e-5)  # sum_j rbf
        np.testing.assert_allclose(row[k : 2 * k], direction * basis, atol=1e-5)  # x
        np.testing.assert_allclose(row[2 * k : 3 * k], 0.0, atol=1e-6)  # y
        np.testing.assert_allclose(row[3 * k :], 0.2 * basis, atol=1e-5)  # closing speed


def autograd_neighbourhood(position, velocity, present, centres):
    """The features as plain autograd computes them: the reference of the written gradient."""
    offset = position[..., None, :, :] - position[..., :, None, :]
    distance = (offset.square().sum(-1) + 1e-6).sqrt()
    direction = offset / distance[..., None]
    closing = -((velocity[..., None, :, :] - velocity[..., :, None, :]) * direction).sum(-1)
    others = present[..., None, :] * (1 - torch.eye(present.shape[-1], dtype=present.dtype))
    basis = torch.exp(-(((distance[..., None] - centres) / RBF_WIDTH) ** 2))
    pair = torch.stack([torch.ones_like(closing), *direction.unbind(-1), closing], dim=-1)
    return torch.einsum("...ijk,...ijf->...ifk", basis, pair * others[..., None]).flatten(-2)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_the_written_gradient_of_the_neighbourhood_is_autograds(critic, dtype):
    g = torch.Generator().manual_seed(3)
    position = (torch.randn(3, 5, 6, 2, generator=g, dtype=dtype) * 2).requires_grad_(True)
    with torch.no_grad():
        position[0, 0, 0] += 9.0  # one robot out of everyone's basis
        position[1, 1, 2] = position[1, 1, 3]  # two robots on one spot
    velocity = torch.randn(3, 5, 6, 2, generator=g, dtype=dtype).requires_grad_(True)
    present = torch.ones(3, 5, 6, dtype=dtype)
    present[2, :, 4:] = 0  # a padded team
    weights = torch.randn(3, 5, 6, 32, generator=g, dtype=dtype)
    net = critic.net.to(dtype)
    try:
        results = []
        plain_autograd = functools.partial(autograd_neighbourhood, centres=net.centres)
        for features in (net._neighbourhood, plain_autograd):
            value = features(position, velocity, present)
            results.append(
                (value, *torch.autograd.grad((value * weights).sum(), (position, velocity)))
            )
        with torch.no_grad():  # no gradient to take (MAPPO): autograd's ops, to the bit
            plain = net._neighbourhood(position, velocity, present)
            assert torch.equal(plain, plain_autograd(position, velocity, present))
    finally:
        critic.net.float()
    tolerance = {"rtol": 1e-10, "atol": 1e-12} if dtype == torch.float64 else {}
    for written, reference in zip(*results, strict=True):
        torch.testing.assert_close(written, reference, **tolerance)
    assert results[0][1][0, 0, 0].abs().max() < 1e-12  # the far robot feels no one


def test_team_state_shares_the_joint_states_own_features():
    positions, velocities, target, offsets = random_team(4)
    team = team_state(positions, velocities, target, offsets)
    joint = joint_state(positions, velocities, target, offsets).reshape(4, -1)
    torch.testing.assert_close(team[:, :6], joint[:, :6])
    torch.testing.assert_close(team[:, 6:8], positions)
    assert (team[:, 8] == 1).all()


def test_grid_offsets_by_hand():
    np.testing.assert_allclose(grid_offsets(2), [[-0.75, 0.0], [0.75, 0.0]])
    # 5 robots: 3 columns, rows of 3 and 2, centred on the centroid.
    five = grid_offsets(5)
    expected = np.array([[0, 0], [1.5, 0], [3, 0], [0, 1.5], [1.5, 1.5]]) - [1.2, 0.6]
    np.testing.assert_allclose(five, expected)
    gaps = np.linalg.norm(five[:, None] - five[None], axis=-1) + np.eye(5) * 9
    assert gaps.min() == pytest.approx(1.5)
    assert FormationConfig(n_agents=16).offset_array().shape == (16, 2)


def test_nearest_neighbour_observation():
    vec = FormationVecEnv(2, FormationConfig(n_agents=3, neighbours=4, max_steps=5))
    assert vec.config.obs_dim == 6 + 5 * 4 + 2
    poses = np.zeros((2, 3, 3))
    poses[:, :, :2] = [[0.0, 0.0], [3.0, 0.0], [0.0, 1.0]]  # robot 0's nearest: 2, then 1
    vec.reset(seed=0, options={"poses": poses, "targets": np.zeros((2, 2))})
    pairs, flags = vec._nearest()
    np.testing.assert_allclose(pairs[0, 0, :2], [0.0, 1.0], atol=1e-3)
    np.testing.assert_allclose(pairs[0, 0, 4:6], [3.0, 0.0], atol=1e-3)
    np.testing.assert_array_equal(flags[0, 0], [1, 1, 0, 0])  # 2 others, 4 slots
    np.testing.assert_array_equal(pairs[0, 0, 8:], 0.0)
    obs = vec._observe()
    assert obs.shape == (2, 3, vec.config.obs_dim)
    np.testing.assert_array_equal(obs[0, 0, 22:26], [1, 1, 0, 0])  # flags are not rotated


def test_team_rows_contract():
    vecs = [FormationVecEnv(2, FormationConfig(n_agents=n, neighbours=3)) for n in (2, 5)]
    rows = TeamRows(vecs)
    assert rows.num_rows == 2 * 2 + 2 * 5 and rows.critic_dim == 5 * TEAM_FEATURES
    np.testing.assert_array_equal(rows.critic_rows, [0, 2, 4, 9])
    np.testing.assert_array_equal(rows.critic_index, [0, 0, 1, 1, 2, 2, 2, 2, 2, 3, 3, 3, 3, 3])
    np.testing.assert_array_equal(rows.row_groups, [2] * 4 + [5] * 10)
    actor, critic = rows.reset(seed=0)
    assert actor.shape == (14, vecs[0].config.obs_dim) and critic.shape == (14, 45)
    # Row 4 is the 5-robot env's first copy: its team state, padded to 5 robots.
    np.testing.assert_allclose(critic[4].reshape(5, -1), vecs[1].team_state()[0], atol=1e-6)
    small = critic[0].reshape(5, -1)
    assert (small[:2, 8] == 1).all() and (small[2:] == 0).all()
    step = rows.step(np.zeros((14, 2)))
    np.testing.assert_array_equal(step.reward[4:9], step.reward[4])
    with pytest.raises(ValueError, match="nearest neighbours"):
        TeamRows([FormationVecEnv(1, FormationConfig(n_agents=2))])


def test_config_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="critic must be one of .*'joint', 'set'.* got 'deep'"):
        MappoConfig(critic="deep")
    with pytest.raises(ValueError, match=r"sizes >= 2, got \[1, 4\]"):
        MappoConfig(critic="set", team_sizes=(1, 4))
    joint = Critic(4)
    with pytest.raises(ValueError, match="trained for 4 robots; this plan has 8.*critic: set"):
        joint.check_team(8)
    with pytest.raises(ValueError, match=r"warmup_share must be in \[0, 1\), got 1.0"):
        MappoConfig(warmup_share=1.0)
    with pytest.raises(ValueError, match=r"warmup_team_sizes .* sizes >= 2, got \[1\]"):
        MappoConfig(warmup_team_sizes=(1,))


SMALL = dataclasses.replace(
    MappoConfig(),
    env=dataclasses.replace(MappoConfig().env, max_steps=60),
    critic="set",
    team_sizes=(2, 4, 6),
    eval_team_sizes=(2, 6),
    num_envs=12,
    eval_episodes=4,
    warmup_share=0.0,
)
SMALL = dataclasses.replace(SMALL, ppo=dataclasses.replace(SMALL.ppo, total_steps=48 * 64 * 6))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    stored = train_mappo(SMALL)
    path = tmp_path_factory.mktemp("set") / "critic.pt"
    torch.save(stored, path)
    return torch.load(path, weights_only=True)


def test_set_training_stores_a_set_critic_that_reloads(trained):
    assert trained["config"]["critic"] == "set" and trained["dims"]["n_agents"] is None
    assert set(trained["evaluation_by_size"]) == {"2", "4", "6"}
    assert trained["curves"]["labels"] == ["2 robots", "4 robots", "6 robots"]
    assert len(trained["curves"]["formation_distance"][-1]) == 3
    critic = critic_from_state(trained)
    assert isinstance(critic, SetCritic)
    agent, config = policy_from_state(trained)
    assert config == SMALL and mappo_config_from_dict(trained["config"]) == SMALL
    team = team_state(*random_team(6))
    with torch.no_grad():
        stored_value = agent.value(pad_team(team, 6).flatten()[None])
    torch.testing.assert_close(stored_value[0], critic(team), rtol=0, atol=1e-6)
    # The stored actor plays a team size it was not trained on.
    result = evaluate_formation(agent, config, episodes=2, n_agents=3, record=1)
    assert len(result["goal_distance"]) == 3 and len(result["trace"][0][0]) == 3
    # And one larger than every trained size: the critic rows are padded to it.
    larger = evaluate_formation(agent, config, episodes=2, n_agents=8, record=0)
    assert len(larger["goal_distance"]) == 8
    with pytest.raises(ValueError, match="cannot evaluate 8"):
        evaluate_formation(agent, MappoConfig(critic="joint"), n_agents=8)


def test_a_warm_up_trains_its_sizes_first_then_every_size(trained):
    config = dataclasses.replace(SMALL, warmup_share=0.5, warmup_team_sizes=(2,))
    logged = []
    stored = train_mappo(config, lambda step, metrics: logged.append((step, metrics)))
    steps = [step for step, _ in logged]
    # 9,216 rows on 2-robot teams (6 updates of 12 copies x 2 x 64), then 9,216 on every
    # size (3 updates of 48 rows x 64); the second phase's steps follow the first's.
    assert steps == [1536 * k for k in range(1, 7)] + [9216 + 3072 * k for k in range(1, 4)]
    assert stored["global_step"] == 18432
    warm_up, rest = logged[:6], logged[6:]
    assert all(np.isnan(m["formation_error_n4"]) for _, m in warm_up)
    assert not np.isnan(warm_up[-1][1]["formation_error_n2"])
    assert not np.isnan(rest[-1][1]["formation_error_n4"])
    assert mappo_config_from_dict(stored["config"]) == config
    trained_apart = torch.cat([v.flatten() for v in stored["critic_state_dict"].values()])
    plain = trained["critic_state_dict"]
    assert not torch.equal(trained_apart, torch.cat([v.flatten() for v in plain.values()]))
    # The joint critic trains its one team size throughout: the warm-up does not apply.
    (only_phase,) = training_phases(dataclasses.replace(config, critic="joint"), rows="the rows")
    assert only_phase == ("the rows", config.ppo)


def test_the_initial_weights_do_not_follow_the_process_thread_count(monkeypatch):
    # Torch's orthogonal init (a QR) gives other bits at 1 and 2 threads; MAPPO builds its
    # agent at its own thread count, so the process's count must change no weight. A test
    # worker's cap of one thread (conftest.py) is lifted, or both counts would be one.
    if hasattr(torch.set_num_threads, "capped_at"):
        monkeypatch.setattr(torch.set_num_threads, "capped_at", 2)
    one_update = dataclasses.replace(SMALL, ppo=dataclasses.replace(SMALL.ppo, total_steps=1))
    previous = torch.get_num_threads()
    try:
        states = []
        for threads in (2, 1):
            torch.set_num_threads(threads)
            states.append(train_mappo(one_update))
    finally:
        torch.set_num_threads(previous)
    for part in ("critic_state_dict", "actor_state_dict"):
        for name, tensor in states[0][part].items():
            assert torch.equal(tensor, states[1][part][name]), f"{part}.{name}"
