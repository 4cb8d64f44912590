"""The strict success criterion of a joint plan, against hand-made plans."""

import numpy as np
import pandas as pd
import pytest

from mrdiff.evaluation.plans import evaluate_plans, success_rates
from mrdiff.evaluation.success import (
    FAILURE_REASONS,
    SuccessCriterion,
    failure_reason,
    joint_success,
)
from mrdiff.maze import Maze

OPEN = Maze.from_yaml_text("name: open\narena: [-10, -10, 10, 10]\nwalls:\n  - [3, -1, 4, 1]\n")
DT = SuccessCriterion().control_period


def line(start, goal, horizon=60, rest=10):
    """A plan from rest that moves at constant speed between `rest` held states at each end
    (every step well within the car's limits when start and goal are a few metres apart)."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    fraction = np.clip((np.arange(horizon) - rest) / (horizon - 1 - 2 * rest), 0, 1)
    smooth = fraction * fraction * (3 - 2 * fraction)  # eases in and out
    return start + smooth[:, None] * (goal - start)


def test_two_robots_on_parallel_lanes_succeed():
    plans = np.stack([line([-8, -5], [-4, -5]), line([-8, -4], [-4, -4])])
    verdict = joint_success(plans, plans[:, -1], OPEN)
    assert verdict["success"] and verdict["failure"] == ""
    assert verdict["min_pair_distance_m"] == pytest.approx(1.0)


def test_a_swap_between_two_states_fails_on_the_pair_although_every_state_is_apart():
    # Two robots 2 m apart swap places in one step: at every state they are 2 m apart, but
    # along the step they pass through each other (closest approach 0).
    a = np.array([[0.0, -5.0], [0.0, -5.0], [2.0, -5.0]])
    b = np.array([[2.0, -5.0], [2.0, -5.0], [0.0, -5.0]])
    verdict = joint_success(np.stack([a, b]), np.array([[2.0, -5.0], [0.0, -5.0]]), OPEN)
    assert not verdict["pair_ok"] and verdict["failure"] == "pair"
    assert verdict["min_pair_distance_m"] == pytest.approx(0.0, abs=1e-9)


def test_a_step_past_a_wall_corner_fails_on_the_wall_though_both_ends_are_clear():
    # The wall [3, 4] x [-1, 1]: a step from (2, 1.2) to (5, 1.2) has both ends 1 m or more
    # from it, and passes 0.2 m above its top face: the body (0.254 m) touches.
    plans = np.stack([line([-8, 6], [-4, 6]), line([-8, 8], [-4, 8])])
    assert joint_success(plans, plans[:, -1], OPEN)["wall_ok"]
    near = plans.copy()
    near[1] = np.concatenate([np.full((30, 2), [2.0, 1.2]), np.full((30, 2), [5.0, 1.2])])
    verdict = joint_success(near, near[:, -1], OPEN)
    assert not verdict["wall_ok"] and verdict["wall_unsafe_robots"] == 1
    assert verdict["min_wall_clearance_m"] == pytest.approx(0.2)


def test_a_jump_fails_on_the_dynamics_and_the_reason_order_is_pair_wall_dynamics_goal_time():
    plans = np.stack([line([-8, -5], [-4, -5]), line([-8, -3], [-4, -3])])
    jump = plans.copy()
    jump[0, 30:] += [0.0, -1.0]  # a 1 m step within one period: 7 m/s
    jump[0, -1] = plans[0, -1] + [0.0, -1.0]
    verdict = joint_success(jump, jump[:, -1], OPEN)
    assert (verdict["pair_ok"], verdict["wall_ok"], verdict["dynamics_ok"]) == (True, True, False)
    assert verdict["failure"] == "dynamics" and verdict["over_limit_robots"] == 1
    # Off the goal by 0.1 m (tolerance 0.05) and over the time limit: dynamics still first.
    verdict = joint_success(jump, jump[:, -1] + 0.1, OPEN, seconds=61.0)
    assert not verdict["goal_ok"] and not verdict["time_ok"] and verdict["failure"] == "dynamics"
    verdict = joint_success(plans, plans[:, -1] + [0.1, 0.0], OPEN, seconds=61.0)
    assert verdict["failure"] == "goal" and verdict["max_goal_error_m"] == pytest.approx(0.1)
    verdict = joint_success(plans, plans[:, -1], OPEN, seconds=61.0)
    assert verdict["failure"] == "time" and not verdict["success"]
    assert joint_success(plans, plans[:, -1], OPEN, seconds=59.0)["success"]


def test_the_dynamics_bound_is_the_cars_limits_with_their_tolerance():
    # From rest, a first step of a dt^2 is an acceleration a (mrdiff.sim.limits).
    limit = SuccessCriterion().limits.accel_from_rest * 1.05
    for accel, ok in ((limit * 0.99, True), (limit * 1.01, False)):
        plan = np.zeros((2, 3, 2))
        plan[0, 1:, 0] = [accel * DT**2, 2 * accel * DT**2]  # then on at the same speed
        plan[1] += [0.0, 3.0]
        assert joint_success(plan, plan[:, -1], OPEN)["dynamics_ok"] is ok


def test_failure_reason_and_the_criterion_refuse_what_they_cannot_read():
    flags = {f"{reason}_ok": True for reason in FAILURE_REASONS}
    assert failure_reason(flags) == ""
    assert failure_reason({**flags, "goal_ok": False, "time_ok": False}) == "goal"
    with pytest.raises(ValueError, match="time_limit must be positive, got 0"):
        SuccessCriterion(time_limit=0)
    with pytest.raises(ValueError, match=r"goals must be \[2, 2\]"):
        joint_success(np.zeros((2, 4, 2)), np.zeros((3, 2)), OPEN)
    with pytest.raises(ValueError, match="NaN"):
        joint_success(np.full((2, 4, 2), np.nan), np.zeros((2, 2)), OPEN)


def _table(method: str, plans: np.ndarray, seconds: float) -> pd.DataFrame:
    """A guided_plans table of one joint plan [N, H, 2] in the paper maze."""
    n, horizon, _ = plans.shape
    return pd.DataFrame(
        {
            "scenario": "hand",
            "maze": "paper",
            "method": method,
            "repeat": 0,
            "agent": np.repeat(np.arange(n), horizon),
            "t": np.tile(np.arange(horizon), n),
            "x": plans[..., 0].ravel(),
            "y": plans[..., 1].ravel(),
            "vx": 0.0,
            "vy": 0.0,
            "goal_x": np.repeat(plans[:, -1, 0], horizon),
            "goal_y": np.repeat(plans[:, -1, 1], horizon),
            "plan_seconds": seconds,
            "paired": True,
            "attempt": 0,
        }
    )


def test_metric_table_carries_the_verdict_and_the_rates_count_each_failure_by_reason():
    # The paper maze's bottom outer corridor, y in [-15, -11.5].
    lanes = np.stack([line([-10, -13.5], [-6, -13.5]), line([-10, -12.5], [-6, -12.5])])
    swap = lanes.copy()
    swap[1] = swap[0][::-1]  # head-on on one lane: they meet
    slow = _table("slow", lanes, 75.0)
    plans = pd.concat([_table("lanes", lanes, 1.0), _table("swap", swap, 1.0), slow])
    metrics = evaluate_plans(plans).set_index("method")
    assert metrics.loc["lanes", "strict_success"] and metrics.loc["lanes", "failure"] == ""
    assert metrics.loc["swap", "failure"] == "pair" and not metrics.loc["swap", "strict_success"]
    assert metrics.loc["slow", "failure"] == "time"
    rates = success_rates(metrics.reset_index()).set_index("method")
    assert rates.loc["lanes", "strict_success"] == 1.0 and rates.loc["swap", "failed_pair"] == 1
    assert rates.loc["slow", "failed_time"] == 1 and rates.loc["slow", "failed_pair"] == 0
    low, high = rates.loc["swap", ["strict_low", "strict_high"]]
    assert low == 0.0 and 0.7 < high < 0.8  # Wilson's 95 % interval of 0 in 1
