import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mrdiff.envs  # noqa: F401  (registers mrdiff/MazeNav-v0)
from mrdiff.envs import MazeNavEnv, MazeNavVecEnv

START, NORTH_GOAL = np.array([-11.0, -11.0]), np.array([-11.0, -8.0])


def _reset_at(env, start, goal, yaw):
    return env.reset(seed=0, options={"start": start, "goal": goal, "yaw": yaw})


def test_registered_env_passes_gymnasium_checker():
    env = gym.make("mrdiff/MazeNav-v0")
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (25,)
    assert env.action_space.shape == (2,)


def test_goal_in_robot_frame_and_lidar_ranges():
    env = MazeNavEnv()
    cfg = env.config
    obs, info = _reset_at(env, START, NORTH_GOAL, 0.0)
    # Goal 3 m north; facing east it is 3 m to the left: robot frame (0, 3) / 10 m.
    np.testing.assert_allclose(obs[:2], [0.0, 0.3], atol=1e-3)
    rays = obs[4 : 4 + cfg.n_rays] * cfg.ray_range
    # From (-11, -11): east the bottom block's face at x = -4 is 7 m away (capped at the
    # 6 m range), west the boundary is 4 m, south the boundary 4 m, north the block at y = -4.
    assert rays[0] == pytest.approx(cfg.ray_range, abs=1e-3)
    assert rays[cfg.n_rays // 2] == pytest.approx(4.0, abs=0.02)
    assert rays[3 * cfg.n_rays // 4] == pytest.approx(4.0, abs=0.02)
    obs, _ = _reset_at(env, START, NORTH_GOAL, np.pi / 2)
    np.testing.assert_allclose(obs[:2], [0.3, 0.0], atol=1e-3)  # now straight ahead


def test_driving_to_the_goal_earns_progress_and_terminates():
    env = MazeNavEnv()
    _reset_at(env, START, NORTH_GOAL, np.pi / 2)
    rewards, terminated = [], False
    for _ in range(40):
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
        rewards.append(reward)
        if terminated:
            break
    assert terminated and not truncated
    assert np.linalg.norm(info["state"][:2] - NORTH_GOAL) < env.config.goal_radius
    assert rewards[-1] > env.config.success_bonus  # the bonus and the last bit of progress
    # Progress rewards add up to the geodesic distance covered, about 3 m minus the radius.
    progress = sum(rewards[:-1]) + env.config.step_cost * (len(rewards) - 1)
    assert 1.5 < progress < 3.0


def test_step_limit_truncates():
    env = MazeNavEnv(max_steps=3)
    _reset_at(env, START, np.array([11.0, 11.0]), 0.0)
    flags = [env.step(np.zeros(2))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_same_seed_same_rollout_and_other_seed_differs():
    def rollout(seed):
        env = MazeNavEnv()
        obs, _ = env.reset(seed=seed)
        trace = [obs]
        rng = np.random.default_rng(0)
        for _ in range(15):
            trace.append(env.step(rng.uniform(-1, 1, 2))[0])
        return np.stack(trace)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.allclose(rollout(3)[0], rollout(4)[0])


def test_bad_options_and_starts_are_refused_clearly():
    with pytest.raises(ValueError, match="unknown MazeNav options \\['speed'\\]; accepted"):
        MazeNavEnv(speed=3)
    with pytest.raises(ValueError, match="max_steps must be >= 1"):
        MazeNavEnv(max_steps=0)
    env = MazeNavEnv()
    with pytest.raises(ValueError, match=r"start \[0.0, 0.0\] is within the robot radius"):
        _reset_at(env, np.zeros(2), NORTH_GOAL, 0.0)
    with pytest.raises(ValueError, match="both a start and a goal"):
        env.reset(options={"goal": NORTH_GOAL})


def test_vector_env_matches_single_env_and_autoresets_in_the_same_step():
    actions = np.random.default_rng(1).uniform(-1, 1, (4, 2))
    single = MazeNavEnv(max_steps=4)
    _reset_at(single, START, NORTH_GOAL, 0.3)
    expected = [single.step(a)[0] for a in actions]

    vec = MazeNavVecEnv(2, max_steps=4)
    starts, goals = np.stack([START, [11.0, 11.0]]), np.stack([NORTH_GOAL, [-11.0, -11.0]])
    vec.reset(seed=0, options={"starts": starts, "goals": goals, "yaws": [0.3, 0.0]})
    for k, a in enumerate(actions):
        obs, _, terminated, truncated, info = vec.step(np.stack([a, -a]))
        if k < 3:
            np.testing.assert_allclose(obs[0], expected[k], atol=1e-6)
            assert info == {}
    # Both copies hit the step limit at step 4: same-step autoreset.
    assert truncated.all() and not terminated.any()
    assert info["_final_obs"].all()
    np.testing.assert_allclose(info["final_obs"][0], expected[3], atol=1e-6)
    assert not np.allclose(obs[0], info["final_obs"][0])  # a fresh episode began
    np.testing.assert_array_equal(info["episode_length"], [4, 4])
    assert vec.observation_space.shape == (2, 25)
