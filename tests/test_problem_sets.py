"""Problem sets of per-robot problems, the conflict and places terms, and the two planners
that solve them (the diffusion model's and the classical grid planner)."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from corridor_plans import corridor_paths

from mrdiff.coordination.compare import car_plan_table, plan_side_by_side
from mrdiff.coordination.dependency_timing import drive_in_order, speed_caps, visit_dependencies
from mrdiff.coordination.grid_planner import (
    GridPlanError,
    GridPlannerConfig,
    free_cells,
    plan_on_grid,
    shortcut_path,
    waypoint_arcs,
)
from mrdiff.coordination.lanes import keep_right
from mrdiff.coordination.per_robot import (
    ModelPlannerConfig,
    blockers,
    plan_with_model,
    sample_paths,
    stretched,
)
from mrdiff.coordination.retiming import RetimingConfig
from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.evaluation.execution import joint_runs
from mrdiff.evaluation.success import joint_success
from mrdiff.evaluation.validity import body_route_length, plan_validity, segment_clearance
from mrdiff.guidance.conflict import conflict_cost
from mrdiff.guidance.place import OthersPlacesTerm
from mrdiff.guidance.wall_safety import WallSafetyConfig
from mrdiff.maze import Maze, load_maze
from mrdiff.scenarios.problem_sets import ProblemError, ProblemSetConfig, problem_set, split_sets
from mrdiff.scenarios.scenario import Scenario

OPEN = Maze.from_yaml_text("name: open\narena: [-6, -6, 6, 6]\nwalls: []\n")


@pytest.mark.parametrize("kind", ["random", "swap", "crossing"])
def test_every_kind_gives_valid_problems_apart_and_off_the_walls(kind):
    maze = load_maze("paper")
    config = ProblemSetConfig(kind=kind, n_robots=8, count=3, seed=5)
    problems = problem_set(config, maze)
    assert [p.name for p in problems] == [f"{kind}8-0", f"{kind}8-1", f"{kind}8-2"]
    for problem in problems:
        points = np.concatenate([problem.starts(), problem.goals()])
        gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)
        assert gaps[np.triu_indices(len(points), 1)].min() >= config.min_gap
        assert maze.sdf(points).min() >= config.clearance
        assert not problem.is_formation and problem.n_robots == 8
    again = problem_set(config, maze)
    np.testing.assert_array_equal(again[2].goals(), problems[2].goals())


def test_random_routes_lie_in_their_bounds_and_swaps_exchange_places():
    maze = load_maze("paper")
    config = ProblemSetConfig(kind="random", n_robots=6, count=2, seed=1, min_route=5, max_route=20)
    for problem in problem_set(config, maze):
        route = body_route_length(maze, problem.starts(), problem.goals())
        assert ((route >= 5) & (route <= 20)).all()
    swap = problem_set(ProblemSetConfig(kind="swap", n_robots=6, count=1, seed=2), maze)[0]
    starts, goals = swap.starts(), swap.goals()
    # Group A (robots 0-2) ends where group B (3-5) starts: each goal of A is within a few
    # metres of B's starts, and the groups' centres are 15-35 m apart by route.
    a, b = starts[:3].mean(0), starts[3:].mean(0)
    assert np.linalg.norm(goals[:3].mean(0) - b) < 4 and np.linalg.norm(goals[3:].mean(0) - a) < 4
    assert 10 <= body_route_length(maze, a, b)[0] <= 40


def test_a_split_derives_each_sets_seed_from_its_own_kind_and_size():
    split = {"seed": 7, "count": 2, "kinds": ["random", "swap"], "sizes": [4, 8]}
    sets = {c.name: c for c in split_sets(split)}
    assert set(sets) == {"random4", "random8", "swap4", "swap8"}
    alone = split_sets({"seed": 7, "count": 2, "kinds": ["swap"], "sizes": [8]})
    assert alone[0].seed == sets["swap8"].seed  # the same set whichever others the split has
    assert len({c.seed for c in sets.values()}) == 4
    shipped = yaml.safe_load(open("configs/problems.yaml"))
    assert {c.name for c in split_sets(shipped["test"])} >= {"random32", "random64", "swap16"}
    with pytest.raises(ProblemError, match="unknown: \\['size'\\]"):
        split_sets({"seed": 1, "count": 1, "size": [4]})


def test_bad_problem_sets_are_refused_with_the_value_named():
    with pytest.raises(ProblemError, match="swap problems need an even n_robots >= 2"):
        ProblemSetConfig(kind="swap", n_robots=5, count=1, seed=0)
    with pytest.raises(ProblemError, match="problem kind must be one of"):
        ProblemSetConfig(kind="ring", n_robots=4, count=1, seed=0)
    tiny = Maze.from_yaml_text("name: tiny\narena: [0, 0, 3, 3]\nwalls: []\n")
    with pytest.raises(ProblemError, match="could not place 16 robots 1.0 m apart"):
        problem_set(ProblemSetConfig(kind="random", n_robots=16, count=1, seed=0, maze="tiny",
                                     min_route=0.5), tiny)  # fmt: skip


def test_the_conflict_cost_counts_the_others_near_the_same_time_by_hand():
    plans = torch.zeros(1, 5, 2)  # one robot standing at the origin
    fixed = torch.full((1, 1, 5, 2), 10.0)
    fixed[0, 0, 2] = torch.tensor([0.3, 0.0])  # another robot 0.3 m away at t = 2 only
    # Window 0: only t = 2 counts, (margin - 0.3)^2 with margin 0.8: 0.25.
    assert conflict_cost(plans, fixed, 0.8, 0).item() == pytest.approx(0.25, rel=1e-4)
    # Window 1: t = 1, 2, 3 of the robot each see the other's t = 2: three times.
    assert conflict_cost(plans, fixed, 0.8, 1).item() == pytest.approx(0.75, rel=1e-4)
    with pytest.raises(ValueError, match=r"fixed must be \[1, K, 5, 2\]"):
        conflict_cost(plans, torch.zeros(1, 1, 4, 2), 0.8, 0)


def test_the_others_places_term_is_the_hinge_to_each_rows_places():
    plans = torch.zeros(2, 3, 2)
    points = torch.tensor([[[0.5, 0.0]], [[5.0, 0.0]]])  # row 0 near a place, row 1 not
    term = OthersPlacesTerm(points, 0.8)
    assert term(plans).item() == pytest.approx(-3 * 0.3**2, rel=1e-4)


def test_the_grid_planner_swaps_two_robots_and_names_a_bad_solver():
    free, centres = free_cells(OPEN, GridPlannerConfig())
    assert free.shape == (16, 16) and centres.shape == (16, 16, 2)
    assert not free[0].any() or OPEN.sdf(centres[0][free[0]]).min() >= 0.404
    starts, goals = np.array([[-4.0, 0.0], [4.0, 0.0]]), np.array([[4.0, 0.0], [-4.0, 0.0]])
    result = plan_on_grid(starts, goals, OPEN, 120)
    assert result.positions.shape == (2, 120, 2)
    np.testing.assert_allclose(result.positions[:, 0], starts)
    np.testing.assert_allclose(result.positions[:, -1], goals, atol=1e-9)
    assert result.verdict == joint_success(result.positions, goals, OPEN, seconds=result.seconds)
    assert result.verdict["pair_ok"] and result.verdict["wall_ok"]
    with pytest.raises(GridPlanError, match="solver must be one of"):
        GridPlannerConfig(solver="astar")


def test_shortcuts_pull_a_staircase_straight_only_as_far_as_they_may_stray():
    # A 45-degree staircase of 0.75 m cells: its corners lie 0.75 / sqrt 2 = 0.53 m off the
    # diagonal from its first to its last point; the line from its first to cell (3, 2)
    # passes cell (1, 0) at 2 / sqrt 13 cells = 0.42 m and cell (1, 1) at 0.21 m.
    stairs = np.array([[0, 0], [1, 0], [1, 1], [2, 1], [2, 2], [3, 2], [3, 3]]) * 0.75 - 2.0
    straight = shortcut_path(stairs, OPEN, 0.404, stray=0.54)
    np.testing.assert_allclose(straight, stairs[[0, -1]])
    np.testing.assert_allclose(shortcut_path(stairs, OPEN, 0.404, stray=0.52), stairs[[0, 5, 6]])
    assert len(shortcut_path(stairs, OPEN, 0.404, stray=0.1)) == len(stairs)
    # A wall across the diagonal: no segment through it is taken, however far it may stray.
    walled = Maze.from_yaml_text(
        "name: w\narena: [-6, -6, 6, 6]\nwalls: [[-0.7, -0.1, -0.5, 0.1]]\n"
    )
    pulled = shortcut_path(stairs, walled, 0.404, stray=10.0)
    assert 2 < len(pulled) < len(stairs)
    assert segment_clearance(walled, pulled[:-1], pulled[1:]).min() >= 0.404


def test_each_waypoint_sits_where_the_smoothed_path_passes_it():
    # An L: (0, 0) -> (2, 0) -> (2, 2), its corner cut to (1.5, 0) -> (2, 0.5).
    waypoints = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    path = np.array([[0.0, 0.0], [1.5, 0.0], [2.0, 0.5], [2.0, 2.0]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    arcs = waypoint_arcs(path, arc, waypoints)
    # The corner's nearest point is the cut's midpoint (1.75, 0.25): 1.5 + sqrt(0.125).
    np.testing.assert_allclose(arcs, [0.0, 1.5 + np.sqrt(0.125), arc[-1]])
    # A path that comes back by its start: the return is not mistaken for the first pass.
    back = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    back_arc = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(waypoint_arcs(back, back_arc, back), [0.0, 1.0, 2.0, 3.0])


def test_the_model_planner_returns_a_judged_plan_from_each_start_to_its_goal():
    torch.manual_seed(0)
    config = DiffusionConfig(knots=0, n_steps=8, dim=8, dim_mults=(1, 2), torch_threads=1)
    low, high = torch.tensor([-6.0, -6.0, -3.0, -3.0]), torch.tensor([6.0, 6.0, 3.0, 3.0])
    model = TrajectoryDiffusion(config, 32, low, high)
    starts, goals = np.array([[-4.0, -2.0], [-4.0, 2.0]]), np.array([[4.0, -2.0], [4.0, 2.0]])
    planner = ModelPlannerConfig(rounds=2)
    result = plan_with_model(model, starts, goals, OPEN, planner, seed=3)
    assert result.positions.shape == (2, 32, 2) and 1 <= result.rounds <= 2
    np.testing.assert_allclose(result.positions[:, 0], starts, atol=1e-4)
    np.testing.assert_allclose(result.positions[:, -1], goals, atol=1e-4)
    again = joint_success(result.positions, goals, OPEN, seconds=result.seconds)
    assert again == result.verdict
    with pytest.raises(ValueError, match="rounds must be >= 1, got 0"):
        ModelPlannerConfig(rounds=0)
    with pytest.raises(ValueError, match="sampling_steps must be None or >= 1, got 0"):
        ModelPlannerConfig(sampling_steps=0)
    # Steps past the model's 8 are all of them; fewer respace the sampler.
    every = sample_paths(
        model, starts, goals, OPEN, ModelPlannerConfig(sampling_steps=None), seed=1
    )
    past = sample_paths(model, starts, goals, OPEN, ModelPlannerConfig(sampling_steps=9), seed=1)
    fewer = sample_paths(model, starts, goals, OPEN, ModelPlannerConfig(sampling_steps=4), seed=1)
    np.testing.assert_array_equal(every, past)
    assert not np.allclose(every, fewer)
    # Lanes: one draw, each path shifted to its right where the shifted path is wall-safe.
    once = ModelPlannerConfig(wall_safety=WallSafetyConfig(attempts=1))
    plain = sample_paths(model, starts, goals, OPEN, once, seed=1)
    laned = sample_paths(
        model, starts, goals, OPEN, dataclasses.replace(once, lane_offset=0.5), seed=1
    )
    shifted = np.stack([keep_right(p, OPEN, 0.5, clearance=once.lane_clearance) for p in plain])
    safe = plan_validity(shifted, starts, goals, OPEN)["wall_safe"]
    assert safe.any() and not np.allclose(laned, plain)
    np.testing.assert_array_equal(laned, np.where(safe[:, None, None], shifted, plain))


def test_a_longer_plan_horizon_stretches_each_path_evenly_and_both_planners_take_it():
    path = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 2.0]]])
    np.testing.assert_allclose(stretched(path, 5)[0], [[0, 0], [0.5, 0], [1, 0], [1.5, 1], [2, 2]])
    assert stretched(path, 3) is not None and np.array_equal(stretched(path, 3), path)
    with pytest.raises(ValueError, match="timing_horizon must be None or >= 2, got 1"):
        ModelPlannerConfig(timing_horizon=1)
    torch.manual_seed(0)
    config = DiffusionConfig(knots=0, n_steps=8, dim=8, dim_mults=(1, 2), torch_threads=1)
    low, high = torch.tensor([-6.0, -6.0, -3.0, -3.0]), torch.tensor([6.0, 6.0, 3.0, 3.0])
    model = TrajectoryDiffusion(config, 32, low, high)
    problem = Scenario("pair", robots=(((-4.0, -2.0), (4.0, -2.0)), ((-4.0, 2.0), (4.0, 2.0))))
    grid = GridPlannerConfig()
    plans = plan_side_by_side(
        model, [problem], OPEN, ModelPlannerConfig(rounds=1), grid, horizon=48
    )
    assert plans.groupby("planner").t.max().to_dict() == {"grid": 47, "model": 47}
    ends = plans[plans.t == 47].sort_values(["planner", "agent"])
    np.testing.assert_allclose(
        ends[["x", "y"]].to_numpy(), np.tile(problem.goals(), (2, 1)), atol=1e-4
    )


def test_the_order_of_visits_makes_the_later_robot_wait_outside_the_shared_cell():
    # Robot 0 passes cell (0, 1) at step 1; robot 1 reaches it at step 2 from (1, 1).
    cells = [[(0, 0), (0, 1), (0, 2)], [(1, 1), (1, 1), (0, 1), (0, 0)]]
    needs = visit_dependencies(cells)
    # Robot 1's waypoints: start 0, (1, 1) 1, (0, 1) 2, (0, 0) 3: it may not pass waypoint 1
    # before robot 0 has reached its waypoint after (0, 1), (0, 2), which is its waypoint 3;
    # and it may not pass waypoint 2 (towards (0, 0)) before robot 0 left (0, 0): waypoint 2.
    assert sorted(needs[1]) == [(0, 2, 3), (0, 3, 2)]
    assert needs[0] == []
    # Driven on lines: robot 1 waits at its waypoint 1 until robot 0 reaches its waypoint 3.
    arcs = [np.array([0.0, 0.0, 1.0, 2.0, 2.0]), np.array([0.0, 0.0, 1.0, 2.0, 2.0])]
    caps = [np.array([[0.0, 3.0], [2.9, 2.9]])] * 2
    s = drive_in_order(arcs, caps, needs, horizon=60, accel=1.8, dt=0.14)
    reach = int(np.argmax(s[0] >= 2.0 - 1e-9))
    assert (s[1, :reach] <= 0.0 + 1e-9).all() and s[1, -1] == pytest.approx(2.0)
    # Speeds change by at most accel dt a period (the last step into the stop by 5 % more).
    speed = np.diff(s, axis=1) / 0.14
    assert (np.abs(np.diff(speed, axis=1)) / 0.14 <= 1.8 * 1.05).all()


def test_speed_caps_are_the_top_speed_on_a_line_and_lower_in_a_turn():
    retiming = RetimingConfig(kind="accel")
    line = np.c_[np.linspace(0.0, 2.0, 21), np.zeros(21)]
    caps = speed_caps(line, np.linspace(0.0, 2.0, 21), retiming)
    # Every 0.02 m of the 2 m; top speed 2.9 m/s is int(2.9 * 0.14 / 0.02) = 20 quanta a
    # period of 0.14 s: 20 * 0.02 / 0.14 = 2.857 m/s.
    assert caps.shape == (2, 101) and caps[0, -1] == pytest.approx(2.0)
    np.testing.assert_allclose(caps[1], 20 * 0.02 / 0.14)
    turn = np.r_[line, np.c_[np.full(20, 2.0), np.linspace(0.1, 2.0, 20)]]
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(turn, axis=0), axis=-1))]
    at_corner = speed_caps(turn, arc, retiming)
    assert at_corner[1].min() < 2.0 and at_corner[1].min() >= 0.02 / 0.14


def test_a_blocker_is_the_robot_whose_plan_alone_leaves_a_path_no_timing():
    horizon = 60
    path = np.c_[np.linspace(-5, 5, horizon), np.zeros(horizon)]  # west to east along y = 0
    parked = np.tile([0.0, 0.2], (horizon, 1))  # stands on the path the whole time
    passing = np.c_[np.zeros(horizon), np.linspace(-5, 5, horizon)]  # crosses it once
    far = np.tile([0.0, 4.0], (horizon, 1))
    timed = np.stack([parked, passing, far])
    config = RetimingConfig(kind="accel", restarts=0)
    assert blockers(path, timed, [0, 1, 2], config) == [0]


def test_joint_runs_drive_every_plan_and_judge_the_whole_run():
    lane, other, head_on = corridor_paths()  # two lanes run clean, head-on collides
    horizon = len(lane)

    def table(problem, a, b):
        rows = []
        for agent, path in enumerate((a, b)):
            rows.append(
                pd.DataFrame(
                    {"problem": problem, "planner": "hand", "agent": agent,
                     "t": np.arange(horizon), "x": path[:, 0], "y": path[:, 1],
                     "goal_x": path[-1, 0], "goal_y": path[-1, 1], "seconds": 1.0, "rounds": 1}
                )
            )  # fmt: skip
        return pd.concat(rows)

    plans = pd.concat([table("lanes", lane, other), table("meet", lane, head_on)])
    missing = table("none", lane, other).assign(x=np.nan, y=np.nan, planner="grid")
    cars = car_plan_table(pd.concat([plans, missing]), "paper")
    assert set(cars.scenario) == {"lanes", "meet"} and (cars["repeat"] == 0).all()
    runs = joint_runs(cars, settle_seconds=3.0).set_index("scenario")
    assert runs.loc["lanes", "clean"] and runs.loc["lanes", "unsettled_cars"] == 0
    assert not runs.loc["meet", "clean"] and runs.loc["meet", "car_contact_share"] > 0


def test_robots_sampled_as_one_team_keep_apart_at_the_same_time():
    torch.manual_seed(0)
    config = DiffusionConfig(knots=0, n_steps=8, dim=8, dim_mults=(1, 2), torch_threads=1)
    low, high = torch.tensor([-6.0, -6.0, -3.0, -3.0]), torch.tensor([6.0, 6.0, 3.0, 3.0])
    model = TrajectoryDiffusion(config, 32, low, high)
    # Two robots whose straight paths cross at the centre half-way through.
    starts, goals = np.array([[-4.0, -2.0], [-4.0, 2.0]]), np.array([[4.0, 2.0], [4.0, -2.0]])
    once = ModelPlannerConfig(wall_safety=WallSafetyConfig(attempts=1), separation_scale=0.0)
    alone = sample_paths(model, starts, goals, OPEN, once, seed=1)
    team = dataclasses.replace(once, separation_scale=1.0, separation_margin=2.0)
    together = sample_paths(model, starts, goals, OPEN, team, seed=1)

    def shortfall(paths):  # the separation hinge's squared shortfall, summed over time
        gap = np.linalg.norm(paths[0] - paths[1], axis=-1)
        return float((np.clip(2.0 - gap, 0.0, None) ** 2).sum())

    assert shortfall(together) < 0.1 * shortfall(alone)
    # Each robot drawn by itself (one pending robot) has no partner: the term is not added.
    one = sample_paths(model, starts, goals, OPEN, team, seed=1, robots=[0])
    np.testing.assert_array_equal(
        one, sample_paths(model, starts, goals, OPEN, once, seed=1, robots=[0])
    )
    with pytest.raises(ValueError, match="separation_scale must be >= 0, got -1"):
        ModelPlannerConfig(separation_scale=-1.0)
    with pytest.raises(ValueError, match="separation_margin must be > 0, got 0"):
        ModelPlannerConfig(separation_margin=0.0)
