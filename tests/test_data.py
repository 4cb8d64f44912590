import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from mrdiff.data import (
    TRAJECTORY_SCHEMA,
    TrajectoryConfig,
    collect_trajectories,
    to_table,
    trajectory_problems,
)
from mrdiff.maze import load_maze
from mrdiff.rl.maze_policy import MazePolicyConfig, train_maze_policy
from mrdiff.rl.ppo import PPOConfig

H = 6


@pytest.fixture(scope="module")
def paper():
    return load_maze("paper")


def _straight_table(n=2):
    """n trajectories driving east along y = -11 from x = -11, ending at their goal."""
    states = np.zeros((n, H, 5))
    states[:, :, 0] = np.linspace(-11, -9, H)
    states[:, :, 1] = -11.0
    pairs = np.tile([-11.0, -11.0, -9.0, -11.0], (n, 1))
    return to_table(states, pairs)


def test_table_has_the_contract_schema_and_h_rows_each(paper):
    table = _straight_table(3)
    assert pa.Schema.from_pandas(table, preserve_index=False).equals(TRAJECTORY_SCHEMA)
    assert table.groupby("traj_id").size().tolist() == [H, H, H]
    assert table.t.tolist()[:H] == list(range(H))
    assert trajectory_problems(table, paper, horizon=H, goal_radius=0.5) == []


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        (lambda t: t.assign(x=np.where(t.t == 2, 0.0, t.x)), "inside a wall"),
        (lambda t: t.assign(y=np.where(t.t == 3, np.nan, t.y).astype(np.float32)), "hold NaN"),
        (lambda t: t[~((t.traj_id == 1) & (t.t == 4))], "do not have 6 rows"),
        (lambda t: t.assign(goal_x=np.float32(-5.0)), "do not end within 0.5 m"),
        (lambda t: t.assign(x=np.where(t.t == 1, -16.0, t.x)), "outside the arena"),
        (lambda t: t.drop(columns="vy"), "column 'vy' is missing"),
        (lambda t: t.assign(t=t.t.astype(np.int64)), "column 't' is int64, expected int16"),
    ],
)
def test_problems_are_found_and_named(paper, breakage, message):
    broken = breakage(_straight_table())
    problems = trajectory_problems(pd.DataFrame(broken), paper, horizon=H, goal_radius=0.5)
    assert any(message in p for p in problems), problems


@pytest.fixture(scope="module")
def policy():
    config = MazePolicyConfig(ppo=PPOConfig(total_steps=110_000), num_envs=64, eval_pairs=20)
    return train_maze_policy(config)


def test_collected_rollouts_are_valid_and_held_at_the_goal(policy, paper):
    config = TrajectoryConfig(n_trajectories=24, batch=32, corner_share=0.5, seed=1)
    table, stats = collect_trajectories(policy, config)
    assert trajectory_problems(table, paper, horizon=176, goal_radius=0.5) == []
    assert table.traj_id.nunique() == 24 and stats["kept"] == 24
    assert stats["failure_share"] == pytest.approx(1 - stats["reached"] / stats["attempted"])
    first = table[table.t == 0]
    np.testing.assert_allclose(first[["x", "y"]], first[["start_x", "start_y"]], atol=0.02)
    # A trajectory that arrived early rests at its goal: the last rows repeat, velocity 0.
    tail = table[table.t >= 170].groupby("traj_id")
    assert (tail.x.nunique() == 1).sum() > 0
    held = table[(table.t == 175)]
    assert np.abs(held[["vx", "vy"]].to_numpy()).max() == 0.0
    assert len(stats["route_lengths"]) == 24


def test_a_useless_policy_fails_clearly(policy):
    useless = {**policy, "state_dict": {k: v * 0 for k, v in policy["state_dict"].items()}}
    config = TrajectoryConfig(n_trajectories=50, batch=16, corner_share=1.0)
    with pytest.raises(ValueError, match="train single_agent_policy longer"):
        collect_trajectories(useless, config)
