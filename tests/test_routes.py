"""The shortest body route as a robot's path, where the sampled one meets a wall."""

import dataclasses

import numpy as np

from mrdiff.coordination.per_robot import ModelPlannerConfig, blockers, with_routes
from mrdiff.coordination.retiming import RetimingConfig, arc_lengths
from mrdiff.coordination.routes import route_path
from mrdiff.evaluation.validity import swept_clearance
from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS

# A wall from the bottom of the arena up to y = 5 between x = -0.5 and 0.5: from (-3, 0) to
# (3, 0) the way is round its top end.
WALL = Maze.from_yaml_text(
    "name: wall\narena: [-10, -10, 10, 10]\nwalls:\n  - [-0.5, -10, 0.5, 5]\n"
)
# The goal (3, 0) boxed in on every side.
BOXED = Maze.from_yaml_text(
    "name: boxed\narena: [-10, -10, 10, 10]\nwalls:\n  - [-0.5, -10, 0.5, 5]\n"
    "  - [1.5, -2, 4.5, -1.5]\n  - [1.5, 1.5, 4.5, 2]\n  - [1.5, -2, 2, 2]\n  - [4, -2, 4.5, 2]\n"
)
START, GOAL = np.array([-3.0, 0.0]), np.array([3.0, 0.0])


def test_the_route_goes_round_the_wall_with_the_body_clear_and_its_ends_exact():
    horizon = 176
    path = route_path(WALL, START, GOAL, horizon)
    assert path.shape == (horizon, 2)
    np.testing.assert_array_equal(path[[0, -1]], [START, GOAL])
    assert swept_clearance(WALL, path[None])[0] >= ROBOT_RADIUS
    # Round the wall's top corners (-0.5, 5) and (0.5, 5): with the body just clear the
    # shortest way is 2 sqrt(2.246^2 + 5.254^2) + 1.508 = 12.94 m; at the route's 0.45 m
    # cells 2 sqrt(2.05^2 + 5.45^2) + 1.9 = 13.55 m, and an 8-connected grid is at most 8 %
    # longer than the straight legs.
    length = arc_lengths(path)[-1]
    assert 12.94 <= length <= 13.55 * 1.08
    assert path[:, 1].max() > 5.0  # over the top of the wall
    # Evenly spread in arc length over the horizon: every step the same along the straight
    # legs, and a chord across a bend of the route shorter.
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= np.median(steps) + 1e-9 and steps.min() > 0.5 * np.median(steps)


def test_no_route_to_a_boxed_in_goal_is_none():
    assert route_path(BOXED, START, GOAL, 50) is None


def test_a_path_through_the_wall_is_replaced_by_the_route_and_a_safe_one_is_kept():
    horizon = 100
    through = np.linspace(START, GOAL, horizon)  # straight through the wall
    clear = np.linspace([-3.0, 8.0], [3.0, 8.0], horizon)  # above it
    config = ModelPlannerConfig()
    paths, routed = with_routes(
        np.stack([through, clear]), np.array([START, clear[0]]), np.array([GOAL, clear[-1]]),
        WALL, config,
    )  # fmt: skip
    assert routed.tolist() == [True, False]
    np.testing.assert_array_equal(paths[0], route_path(WALL, START, GOAL, horizon))
    np.testing.assert_array_equal(paths[1], clear)
    # Off, or where no route exists, the path is kept as sampled.
    off = dataclasses.replace(config, route_fallback=False)
    kept, routed = with_routes(through[None], START[None], GOAL[None], WALL, off)
    np.testing.assert_array_equal(kept[0], through)
    assert not routed.any()
    kept, routed = with_routes(through[None], START[None], GOAL[None], BOXED, config)
    np.testing.assert_array_equal(kept[0], through)
    assert not routed.any()


def test_a_path_that_grazes_the_wall_drives_the_route_that_keeps_the_margin():
    # Round the wall's top 0.27 m off every face: wall-safe (0.254) but within the 0.05 m
    # margin, where the route (0.45 m cells, smoothed) keeps more.
    up = np.c_[np.linspace(-3.0, -0.77, 20), np.linspace(0.0, 5.27, 20)]
    over = np.c_[np.linspace(-0.77, 0.77, 10), np.full(10, 5.27)]
    down = np.c_[np.linspace(0.77, 3.0, 20), np.linspace(5.27, 0.0, 20)]
    grazing = np.concatenate([up, over[1:], down[1:]])
    clearance = swept_clearance(WALL, grazing[None])[0]
    assert ROBOT_RADIUS <= clearance < ROBOT_RADIUS + 0.05
    route = route_path(WALL, START, GOAL, len(grazing))
    assert swept_clearance(WALL, route[None])[0] >= ROBOT_RADIUS + 0.05
    config = ModelPlannerConfig()
    assert config.wall_margin == 0.05
    paths, routed = with_routes(grazing[None], START[None], GOAL[None], WALL, config)
    assert routed.tolist() == [True]
    np.testing.assert_array_equal(paths[0], route)
    # No margin: a wall-safe path is kept as sampled.
    none = dataclasses.replace(config, wall_margin=0.0)
    kept, routed = with_routes(grazing[None], START[None], GOAL[None], WALL, none)
    np.testing.assert_array_equal(kept[0], grazing)
    assert not routed.any()
    # A margin no route keeps leaves the wall-safe path as it is.
    wide = dataclasses.replace(config, wall_margin=2.0)
    kept, routed = with_routes(grazing[None], START[None], GOAL[None], WALL, wide)
    np.testing.assert_array_equal(kept[0], grazing)
    assert not routed.any()


def test_a_path_no_timing_fits_even_alone_has_no_blockers():
    # 40 m in 30 states of 0.14 s asks 9.5 m/s of a car that tops at 2.9: no timing alone,
    # so the robot parked on it is not what blocks it.
    horizon = 30
    path = np.c_[np.linspace(-20, 20, horizon), np.zeros(horizon)]
    parked = np.tile([0.0, 0.2], (horizon, 1))
    config = RetimingConfig(kind="accel", restarts=0)
    assert blockers(path, parked[None], [0], config) == []
    # The same robot parked on a path that fits the horizon alone blocks it.
    short = np.c_[np.linspace(-2, 2, horizon), np.zeros(horizon)]
    assert blockers(short, parked[None], [0], config) == [0]


def test_the_planner_without_the_model_times_every_robot_on_its_route():
    from mrdiff.coordination.per_robot import plan_on_routes

    # Two robots round the wall's top in opposite directions: both on their routes, kept
    # apart by the timing (and its lanes), each at its goal at the end.
    starts, goals = np.array([START, GOAL]), np.array([GOAL, START])
    plan = plan_on_routes(starts, goals, WALL, 176)
    assert plan.routed == (0, 1) and plan.rounds == 1
    np.testing.assert_allclose(plan.positions[:, -1], goals, atol=1e-6)
    assert plan.verdict["success"], plan.verdict
    # A robot with no route drives the straight line, which fails by a wall.
    boxed = plan_on_routes(START[None], GOAL[None], BOXED, 176)
    assert not boxed.verdict["success"] and boxed.verdict["failure"] == "wall"
    assert boxed.routed == ()
