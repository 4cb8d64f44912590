import dataclasses

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from mrdiff.evaluation.validity import swept_clearance
from mrdiff.maze import load_maze
from mrdiff.rl.maze_policy import MazePolicyConfig, train_maze_policy
from mrdiff.rl.ppo import PPOConfig
from mrdiff.rl.trajectories import (
    TRAJECTORY_SCHEMA,
    TrajectoryConfig,
    arrival_steps,
    collect_trajectories,
    span_horizon,
    to_table,
    trajectory_problems,
)
from mrdiff.sim.car import ROBOT_RADIUS

pytestmark = pytest.mark.slow

H = 6
MAX_STEP = TrajectoryConfig().max_step  # 3 m/s x 0.14 s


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


def _held_tail(table):
    """The first layout: arrive at t = 4, then rest at the goal for the last row."""
    held = table.assign(x=np.where(table.t == 5, table.x.where(table.t == 4).ffill(), table.x))
    return held.assign(goal_x=held.x.where(held.t == 5).bfill().astype(np.float32))


def test_table_has_the_contract_schema_and_h_rows_each(paper):
    table = _straight_table(3)
    assert pa.Schema.from_pandas(table, preserve_index=False).equals(TRAJECTORY_SCHEMA)
    assert table.groupby("traj_id").size().tolist() == [H, H, H]
    assert table.t.tolist()[:H] == list(range(H))
    assert trajectory_problems(table, paper, horizon=H, max_step=MAX_STEP) == []


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        (lambda t: t.assign(x=np.where(t.t == 2, 0.0, t.x)), "inside a wall"),
        (lambda t: t.assign(y=np.where(t.t == 3, np.nan, t.y).astype(np.float32)), "hold NaN"),
        (lambda t: t[~((t.traj_id == 1) & (t.t == 4))], "do not have 6 rows"),
        (lambda t: t.assign(goal_x=np.float32(-5.0)), "do not end on their goal"),
        (lambda t: t.assign(start_y=np.float32(-10.0)), "do not start on their start"),
        (lambda t: t.assign(x=np.where(t.t == 2, -9.6, t.x).astype(np.float32)), "over 0.420 m"),
        (lambda t: t.assign(x=np.where(t.t == 1, -16.0, t.x)), "outside the arena"),
        (_held_tail, "held (zero-motion) tail"),
        (lambda t: t.drop(columns="vy"), "column 'vy' is missing"),
        (lambda t: t.assign(t=t.t.astype(np.int64)), "column 't' is int64, expected int16"),
    ],
)
def test_problems_are_found_and_named(paper, breakage, message):
    broken = breakage(_straight_table())
    problems = trajectory_problems(pd.DataFrame(broken), paper, horizon=H, max_step=MAX_STEP)
    assert any(message in p for p in problems), problems


@pytest.fixture(scope="module")
def policy():
    config = MazePolicyConfig(ppo=PPOConfig(total_steps=110_000), num_envs=64, eval_pairs=20)
    return train_maze_policy(config)


def test_span_horizon_lands_arrival_on_the_last_step_at_the_driven_speeds():
    # Driven 0.4 m a step east from (0, 0) for 10 steps, stopping 0.3 m short of the goal.
    driven = np.zeros((11, 5))
    driven[:, 0] = 0.4 * np.arange(11)
    out = span_horizon(driven, [0.0, 0.0], [4.3, 0.0], horizon=21, control_period=0.14)
    np.testing.assert_array_equal(out[0, :2], [0.0, 0.0])
    np.testing.assert_array_equal(out[-1, :2], [4.3, 0.0])
    # 10 steps, then the 0.3 m gap at the last speed (0.75 of a step): 10.75 steps over 20.
    steps = np.diff(out[:, 0])
    np.testing.assert_allclose(steps, 4.3 / 20, atol=1e-12)
    np.testing.assert_allclose(out[1:, 3], steps / 0.14)
    np.testing.assert_array_equal(out[0, 3:], [0.0, 0.0])  # at rest at the start


def test_collected_rollouts_span_the_horizon(policy, paper):
    config = TrajectoryConfig(n_trajectories=24, batch=32, corner_share=0.5, seed=1)
    table, stats = collect_trajectories(policy, config)
    assert trajectory_problems(table, paper, horizon=176, max_step=MAX_STEP) == []
    assert table.traj_id.nunique() == 24 and stats["kept"] == 24
    usable = stats["reached"] - stats["too_fast"]
    assert stats["failure_share"] == pytest.approx(1 - usable / stats["attempted"])
    first = table[table.t == 0]
    np.testing.assert_array_equal(first[["x", "y"]], first[["start_x", "start_y"]])
    assert np.abs(first[["vx", "vy"]].to_numpy()).max() == 0.0  # at rest at the start
    # Every trajectory arrives exactly at t = H-1 and moves at every step before it.
    assert (arrival_steps(table) == 175).all()
    xy = table.sort_values(["traj_id", "t"])[["x", "y"]].to_numpy().reshape(24, 176, 2)
    steps = np.linalg.norm(np.diff(xy, axis=1), axis=-1)
    assert steps.min() > 0 and steps.max() <= MAX_STEP
    # Time-scaling only slows the policy down: it arrived by t = H-1 on its own.
    assert (stats["rollout_arrivals"] <= 175).all() and (stats["rollout_arrivals"] > 0).all()
    np.testing.assert_allclose(stats["mean_speeds"], stats["path_lengths"] / (175 * 0.14))
    assert len(stats["route_lengths"]) == 24


def test_wall_safe_only_keeps_the_rollouts_whose_body_clears_every_wall(policy, paper):
    config = TrajectoryConfig(n_trajectories=24, batch=32, corner_share=0.5, seed=1)
    _, everything = collect_trajectories(policy, config)
    safe_config = dataclasses.replace(config, wall_safe_only=True)
    table, stats = collect_trajectories(policy, safe_config)
    xy = table.sort_values(["traj_id", "t"])[["x", "y"]].to_numpy().reshape(24, 176, 2)
    clearance = swept_clearance(paper, xy)
    assert (clearance >= ROBOT_RADIUS).all()
    assert everything["not_wall_safe"] == 0 and stats["not_wall_safe"] >= 0
    usable = stats["reached"] - stats["too_fast"] - stats["not_wall_safe"]
    assert stats["failure_share"] == pytest.approx(1 - usable / stats["attempted"])


def test_a_useless_policy_fails_clearly(policy):
    useless = {**policy, "state_dict": {k: v * 0 for k, v in policy["state_dict"].items()}}
    config = TrajectoryConfig(n_trajectories=50, batch=16, corner_share=1.0)
    with pytest.raises(ValueError, match="train single_agent_policy longer"):
        collect_trajectories(useless, config)
