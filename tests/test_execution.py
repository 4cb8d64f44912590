"""Executing plans in MuJoCo: the pure-pursuit follower, contact counting, the plan-table
checks and the execution metrics (mrdiff/sim/follow.py, mrdiff/evaluation/execution.py)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pandas as pd
import pytest

from mrdiff.evaluation.execution import (
    ContactSim,
    ExecutionConfig,
    PlanTableError,
    check_plan_table,
    execute_plans,
    execution_metrics,
    execution_summary,
    paired_delta,
)
from mrdiff.evaluation.metrics import interference
from mrdiff.maze import Maze
from mrdiff.sim.car import SimConfig, car_geometry
from mrdiff.sim.follow import FollowerConfig, PurePursuit, plan_headings
from mrdiff.sim.worlds import maze_world

GEOM = car_geometry()
SIM = SimConfig(nthread=1)
DT = SIM.control_period
H = 176
# Open ground with one wall far from every reference below; the arena holds a 48 m straight.
OPEN = Maze.from_yaml_text(
    "name: open\narena: [-5, -20, 60, 20]\nwalls:\n  - [55, 15, 56, 16]\n", source="open"
)
CONFIG = ExecutionConfig(sim=SIM)


def resample(curve: np.ndarray, speed: float, accel: float = 1.5) -> np.ndarray:
    """H states along the polyline curve [K, 2]: from rest at accel up to speed, then constant
    (a reference the car can drive: it accelerates at about 2 m/s^2)."""
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=-1))])
    t = np.arange(H) * DT
    ramp = speed / accel
    s = np.where(t < ramp, 0.5 * accel * t**2, 0.5 * accel * ramp**2 + speed * (t - ramp))
    s = np.minimum(s, along[-1])
    return np.stack([np.interp(s, along, curve[:, k]) for k in (0, 1)], axis=-1)


def plan_table(joint: dict, maze: str = "open") -> pd.DataFrame:
    """A guided_plans-like table: (scenario, method, repeat) -> positions [N, H, 2]."""
    frames = []
    for (scenario, method, repeat), positions in joint.items():
        for agent, path in enumerate(positions):
            frames.append(
                pd.DataFrame(
                    {
                        "scenario": scenario,
                        "maze": maze,
                        "method": method,
                        "repeat": repeat,
                        "agent": agent,
                        "t": np.arange(len(path)),
                        "x": path[:, 0],
                        "y": path[:, 1],
                        "goal_x": path[-1, 0],
                        "goal_y": path[-1, 1],
                    }
                )
            )
    return pd.concat(frames, ignore_index=True)


def parked(point) -> np.ndarray:
    return np.repeat(np.asarray(point, dtype=float)[None], H, axis=0)


u = np.linspace(0, 1, 4000)
STRAIGHT = resample(np.stack([60 * u, np.zeros_like(u)], -1), speed=2.0)
S_CURVE = resample(np.stack([50 * u, 2 * np.sin(50 * u * 2 * np.pi / 8)], -1), speed=1.8)
CIRCLE = resample(np.stack([3 * np.sin(4 * np.pi * u), 3 - 3 * np.cos(4 * np.pi * u)], -1), 1.5)


def test_follower_steers_by_pure_pursuit_from_the_rear_axle():
    # The plan runs along y = 0.3 at 0.1 m a step; the car sits at the origin facing +x.
    reference = np.stack([0.1 * np.arange(H), np.full(H, 0.3)], -1)[None]
    follower = PurePursuit(reference, DT, GEOM)
    throttle, steering = follower.actions(0, np.array([[0.0, 0.0, 0.0, 0.0, 0.0]]))[0]
    # By hand: the look-ahead circle (radius 0.6 + 0.25 v) around the rear axle (-0.15, 0)
    # meets the line at x = -0.15 + sqrt(L^2 - 0.3^2).
    speed = 0.1 / DT
    lookahead = 0.6 + 0.25 * speed
    dx = math.sqrt(lookahead**2 - 0.3**2)
    alpha = math.atan2(0.3, dx)
    delta = math.atan(2 * GEOM.wheelbase * math.sin(alpha) / lookahead)
    assert steering == pytest.approx(delta / GEOM.max_steer, rel=1e-6)
    # On time (the plan's state 0 is beside the car): the wheel speed is the plan's.
    assert throttle == pytest.approx(speed / GEOM.top_speed, rel=1e-6)
    # One metre behind the plan's timing the speed loop adds speed_gain per metre.
    behind = follower.actions(0, np.array([[-1.0, 0.3, 0.0, 0.0, 0.0]]))[0, 0]
    assert behind == pytest.approx((speed + 2.0 * 1.0) / GEOM.top_speed, rel=1e-6)
    # Mirrored, it steers the other way.
    mirrored = PurePursuit(reference * [1, -1], DT, GEOM).actions(0, np.zeros((1, 5)))[0, 1]
    assert mirrored == pytest.approx(-steering)


def test_follower_rejects_bad_input():
    with pytest.raises(ValueError, match=r"reference must be \[B, H >= 2, 2\]"):
        PurePursuit(np.zeros((3, 2)), DT, GEOM)
    with pytest.raises(ValueError, match="step k must be in"):
        PurePursuit(np.zeros((1, 5, 2)), DT, GEOM).actions(4, np.zeros((1, 5)))
    with pytest.raises(ValueError, match="lookahead_min must be > 0"):
        FollowerConfig(lookahead_min=0.0)


def test_cars_track_a_straight_and_curved_references():
    references = {"straight": STRAIGHT, "s_curve": S_CURVE, "circle": CIRCLE + [20.0, -8.0]}
    # One car a world: each joint plan is the reference and a car parked out of the way.
    joint = {
        (name, "baseline", 0): np.stack([ref, parked([50.0 - 10 * i, 15.0])])
        for i, (name, ref) in enumerate(references.items())
    }
    executed = execute_plans(plan_table(joint), CONFIG, mazes={"open": OPEN})
    moving = executed[executed.agent == 0]
    error = moving.groupby("scenario").tracking_error_m
    mean, worst = error.mean(), error.max()
    # Measured: straight 0.006 / 0.036 m, S-curve (0.8 m radius bends) 0.07 / 0.23 m,
    # circle 0.03 / 0.045 m (mean / max).
    assert mean["straight"] < 0.03 and worst["straight"] < 0.08
    assert mean["circle"] < 0.06 and worst["circle"] < 0.1
    assert mean["s_curve"] < 0.12 and worst["s_curve"] < 0.3
    assert moving[moving.t == H - 1].at_goal.all()
    assert not executed.car_contact.any() and not executed.wall_contact.any()
    assert not executed.flipped.any()
    # The parked cars stay put.
    assert executed[executed.agent == 1].tracking_error_m.max() < 0.02
    # The straight keeps the plan's timing, not only its path: 2 m/s on time at t = 100.
    at_100 = moving[(moving.scenario == "straight") & (moving.t == 100)].iloc[0]
    assert at_100.x == pytest.approx(STRAIGHT[100, 0], abs=0.05)
    assert abs(at_100.yaw) < 0.02


def test_cars_start_facing_their_plans_first_move():
    refs = np.stack([STRAIGHT, STRAIGHT[:, ::-1], parked([1.0, 1.0])])
    np.testing.assert_allclose(plan_headings(refs), [0.0, math.pi / 2, 0.0], atol=1e-9)
    # A first millimetre off the route: the first move points away, 1 m on points along it.
    hook = STRAIGHT.copy()
    hook[1] = hook[0] + [0.0, -0.002]
    assert plan_headings(hook[None])[0] == pytest.approx(-math.pi / 2)
    assert abs(plan_headings(hook[None], distance=1.0)[0]) < 0.01
    np.testing.assert_allclose(plan_headings(refs, distance=1.0)[:2], [0.0, math.pi / 2], atol=1e-9)


def _contact_pairs(model: mujoco.MjModel, data: mujoco.MjData) -> set[tuple[str, str]]:
    names = {
        tuple(sorted((model.geom(c.geom1).name, model.geom(c.geom2).name))) for c in data.contact
    }
    return {pair for pair in names if "ground" not in pair[0] + pair[1]}


def test_contacts_are_counted_on_a_staged_collision():
    maze = Maze.from_yaml_text("name: wall\narena: [-10, -10, 10, 10]\nwalls:\n  - [3, -1, 4, 1]\n")
    model = maze_world(maze, 3, SIM, contact_sensors=True)
    sim = ContactSim(model, 1, 3, SIM)
    # Cars 0 and 1 head-on 1.2 m apart; car 2 1 m from the wall's face, facing it.
    sim.reset(np.arange(1), np.array([[[-0.6, 5, 0], [0.6, 5, np.pi], [2.0, 0, 0]]]))
    actions = np.array([[[0.4, 0], [0.4, 0], [0.4, 0]]])
    flags, gaps, clearance = [], [], []
    for _ in range(12):
        flags.append(sim.step_contacts(actions)[0])
        xy = sim.states()[0, :, :2]
        gaps.append(np.linalg.norm(xy[0] - xy[1]))
        clearance.append(maze.sdf(xy[2:])[0])
    flags, gaps, clearance = np.array(flags), np.array(gaps), np.array(clearance)
    car, wall = flags[..., 0], flags[..., 1]
    # Nothing touches at first; the head-on pair both report their contact, at the same steps.
    assert not flags[0].any()
    assert car[:, 0].any() and np.array_equal(car[:, 0], car[:, 1]) and not car[:, 2].any()
    assert wall[:, 2].any() and not wall[:, :2].any()
    # A contact means the bumpers (radius 0.254 m) met within one control period of motion.
    first_car, first_wall = np.argmax(car[:, 0]), np.argmax(wall[:, 2])
    assert gaps[first_car] < 2 * GEOM.radius + 0.1 and gaps[: first_car - 1].min() > 2 * GEOM.radius
    assert clearance[first_wall] < GEOM.radius + 0.1
    assert clearance[: first_wall - 1].min() > GEOM.radius
    # The sensors agree with MuJoCo's contact list of the same state.
    data = sim.batch.get_data(0)
    mujoco.mj_forward(model, data)
    pairs = _contact_pairs(model, data)
    sim.batch.forward()
    now = sim.contacts_now()[0]
    assert (("car0/car_bumper", "car1/car_bumper") in pairs) == now[0, 0] == now[1, 0]
    assert any("car2/bumper" in p and "wall0" in p for p in pairs) == now[2, 1]
    assert now[0, 0] and now[2, 1]  # the cars are still pushing


def test_executed_contacts_of_a_head_on_plan():
    # Two robots planned straight through each other, each for 10 m.
    ahead = resample(np.stack([10 * u, np.zeros_like(u)], -1), speed=1.5)
    joint = {("crash", "baseline", 0): np.stack([ahead, ahead * [-1, 1] + [10, 0]])}
    executed = execute_plans(plan_table(joint), CONFIG, mazes={"open": OPEN})
    car = executed.pivot(index="t", columns="agent", values="car_contact").to_numpy()
    assert car.any() and np.array_equal(car[:, 0], car[:, 1])
    # They block each other: neither gets past the middle, so neither reaches its goal.
    xy = executed.pivot(index="t", columns="agent", values="x").to_numpy()
    assert (xy[:, 0] < xy[:, 1]).all()
    (metrics,) = execution_metrics(executed, mazes={"open": OPEN}).to_dict("records")
    assert metrics["car_contact_pct"] == pytest.approx(100 * car.mean())
    assert metrics["goal_reach_pct"] == 0.0
    assert metrics["tracking_error_max_m"] > 3.0
    positions = executed.sort_values(["agent", "t"])[["x", "y"]].to_numpy(float).reshape(2, H, 2)
    expected = interference(positions, np.array([[10.0, 0.0], [0.0, 0.0]]), OPEN)
    assert metrics["r_agent"] == pytest.approx(expected["r_agent"])
    assert metrics["r_agent"] > 0


def test_bad_plan_tables_fail_before_any_simulation():
    # maze "nowhere" does not exist: reaching the simulation would raise a MazeError instead.
    good = plan_table({("s", "baseline", 0): np.stack([STRAIGHT, parked([0, 5])])}, "nowhere")
    with pytest.raises(PlanTableError, match=r"lacks columns \['maze', 'y'\]"):
        execute_plans(good.drop(columns=["maze", "y"]), CONFIG)
    broken = good.copy()
    broken.loc[(broken.agent == 1) & (broken.t == 7), "x"] = np.nan
    with pytest.raises(
        PlanTableError,
        match=r"1 plan states are not finite .* repeat 0, agent 1, t 7: x = nan, y = 5.0",
    ):
        execute_plans(broken, CONFIG)
    broken = good.copy()
    broken.loc[3, "y"] = np.inf
    with pytest.raises(PlanTableError, match="not finite"):
        check_plan_table(broken)
    with pytest.raises(PlanTableError, match="is not one row per agent and t = 0..H-1"):
        execute_plans(good[good.t != 50], CONFIG)
    with pytest.raises(PlanTableError, match="no rows"):
        check_plan_table(good.iloc[:0])


def test_paired_delta_and_summary():
    values = pd.Series([1.0, 2.0, 6.0])
    reference = pd.Series([0.0, 0.0, 3.0])
    delta, half = paired_delta(values, reference)
    # Differences 1, 2, 3: mean 2, std 1, t(0.975, 2) = 4.3027.
    assert delta == pytest.approx(2.0)
    assert half == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    assert math.isnan(paired_delta(values[:1], reference[:1])[1])
    table = pd.DataFrame(
        {
            "scenario": "s",
            "method": ["baseline"] * 3 + ["guided"] * 3,
            "repeat": [0, 1, 2] * 2,
            "car_contact_pct": [*reference, *values],
            "r_agent": [10.0, 10.0, 10.0, 8.0, 9.0, 7.0],
        }
    )
    summary = execution_summary(table).set_index("method")
    assert summary.loc["guided", "car_contact_pct_delta"] == pytest.approx(2.0)
    assert summary.loc["guided", "r_agent_delta"] == pytest.approx(-2.0)
    assert summary.loc["baseline", "car_contact_pct_delta"] == 0.0
    assert summary.loc["guided", "car_contact_pct_mean"] == pytest.approx(3.0)


def test_joint_plans_of_different_sizes_run_in_their_own_batches():
    lane = resample(np.stack([30 * u, np.zeros_like(u)], -1), speed=1.0)  # moving to the end
    joint = {
        ("pair", "baseline", 0): np.stack([lane, lane + [0, 3]]),
        ("trio", "baseline", 0): np.stack([lane + [0, -3], lane + [0, -6], lane + [0, -9]]),
        ("trio", "guided", 0): np.stack([lane + [0, -3], lane + [0, -6], lane + [0, -9]]),
    }
    executed = execute_plans(plan_table(joint), CONFIG, mazes={"open": OPEN})
    metrics = execution_metrics(executed, mazes={"open": OPEN}).set_index(["scenario", "method"])
    assert executed.groupby("scenario").agent.nunique().to_dict() == {"pair": 2, "trio": 3}
    assert len(executed) == (2 + 3 + 3) * H
    # 3 m apart the whole way: no interference, no contact, every car on time at its goal.
    assert (metrics.r_agent == 0).all() and (metrics.car_contact_pct == 0).all()
    assert (metrics.goal_reach_pct == 100).all() and (metrics.tracking_error_max_m < 0.1).all()
    # The same plans in the same physics give the same execution, world for world.
    trio = executed[executed.scenario == "trio"]
    np.testing.assert_array_equal(
        trio[trio.method == "baseline"].x.to_numpy(), trio[trio.method == "guided"].x.to_numpy()
    )
