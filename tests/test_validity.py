import numpy as np
import pytest
import torch

from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.diffusion.spline import fit_control_points
from mrdiff.evaluation.execution import drive_single_plans
from mrdiff.evaluation.validity import (
    PairSetConfig,
    body_route_length,
    check_free_point,
    pair_set,
    plan_validity,
    segment_clearance,
    validity_summary,
)
from mrdiff.guidance.wall_safety import (
    FreeSpaceProjection,
    WallSafetyConfig,
    best_candidates,
    candidate_score,
    sample_wall_safe,
)
from mrdiff.maze import Maze, MazeError, load_maze
from mrdiff.scenarios.scenario import Scenario, ScenarioError
from mrdiff.sim.car import ROBOT_RADIUS

R = ROBOT_RADIUS


def box_maze(*walls, arena=(-5.0, -5.0, 5.0, 5.0)) -> Maze:
    return Maze("box", arena, np.array(walls, dtype=float).reshape(-1, 4))


def test_a_step_past_a_corner_is_measured_at_its_closest_approach_not_at_its_ends():
    maze = box_maze([0.0, 0.0, 1.0, 1.0])
    a, b = np.array([3.0, 0.0]), np.array([0.0, 3.0])
    # Both ends are 2 m from the box; the line x + y = 3 passes (1, 1) at 1 / sqrt(2).
    assert maze.sdf(np.stack([a, b])) == pytest.approx([2.0, 2.0])
    assert segment_clearance(maze, a, b) == pytest.approx(1 / np.sqrt(2), abs=1e-12)


def test_a_step_through_a_thin_wall_is_caught_with_its_depth():
    maze = box_maze([0.0, -1.0, 0.2, 1.0])
    a, b = np.array([-0.5, 0.0]), np.array([0.7, 0.0])
    assert (maze.sdf(np.stack([a, b])) >= 0.5 - 1e-12).all()  # both states clear
    assert segment_clearance(maze, a, b) == pytest.approx(-0.1, abs=1e-12)
    # A diagonal through the box: deepest at the box's centre line.
    assert segment_clearance(maze, [-1.0, -0.5], [1.2, 0.5]) == pytest.approx(-0.1, abs=1e-9)


def test_segment_clearance_is_the_exact_minimum_of_the_sdf_along_the_segment():
    maze = load_maze("paper")
    rng = np.random.default_rng(3)
    a = rng.uniform(-16, 16, (3000, 2))
    b = a + rng.normal(0, 3, (3000, 2))
    b[:50] = a[:50]  # zero-length steps
    b[50:100, 1] = a[50:100, 1]  # axis-parallel steps
    exact = segment_clearance(maze, a, b)
    s = np.linspace(0, 1, 4001)[:, None, None]
    dense = maze.sdf(a[None] + s * (b - a)[None]).min(axis=0)
    # Never above any sampled point, and within what the sampling can miss (step / 4000).
    assert (exact <= dense + 1e-12).all()
    assert np.abs(dense - exact).max() <= np.linalg.norm(b - a, axis=1).max() / 4000
    assert segment_clearance(maze, a[:7].reshape(7, 1, 2), b[:7].reshape(7, 1, 2)).shape == (7, 1)


def test_body_route_length_against_a_hand_computation():
    maze = box_maze([-1.0, -1.0, 1.0, 1.0])
    # Over the top: to the inflated corner (-1 - r, 1 + r), along the top, down to the goal.
    expected = 2 * np.hypot(2 - R, 1 + R) + 2 * (1 + R)
    route = body_route_length(maze, [[-3.0, 0.0]], [[3.0, 0.0]])
    assert route[0] == pytest.approx(expected, rel=1e-5)
    # In line of sight the route is the straight line.
    assert body_route_length(maze, [[-3.0, 2.0]], [[3.0, 2.0]])[0] == pytest.approx(6.0)
    # A goal walled off is unreachable.
    closed = box_maze([-5.0, -0.5, 5.0, 0.5])
    assert np.isinf(body_route_length(closed, [[0.0, -3.0]], [[0.0, 3.0]])[0])


def test_starts_and_goals_a_body_cannot_stand_on_are_refused_by_name():
    maze = box_maze([0.0, 0.0, 1.0, 1.0])
    with pytest.raises(MazeError, match=r"goal \[0.5, 0.5\] is inside a wall .* -0.500 m"):
        check_free_point(maze, [0.5, 0.5], what="goal")
    with pytest.raises(MazeError, match=r"start \[1.1, 0.5\] is too close .* 0.100 m"):
        check_free_point(maze, [1.1, 0.5], what="start")
    with pytest.raises(MazeError, match=r"start \[7.0, 0.0\] lies outside the arena .* -2.000 m"):
        check_free_point(maze, [7.0, 0.0], what="start")
    check_free_point(maze, [3.0, 3.0], what="start")
    scenario = Scenario("off", (7.0, 0.0), (0.0, 3.0), ((0.0, 0.0), (0.0, 1.0)))
    with pytest.raises(ScenarioError, match=r"robot 0's start \[7.0, 0.0\] lies outside"):
        scenario.validate(maze)


def test_pair_sets_are_fixed_by_their_seed_and_keep_their_bounds():
    maze = load_maze("paper")
    config = PairSetConfig(n=40, seed=5, min_route=10.0, max_route=30.0)
    starts, goals = pair_set(maze, config)
    again = pair_set(maze, config)
    assert np.array_equal(starts, again[0]) and np.array_equal(goals, again[1])
    assert starts.shape == goals.shape == (40, 2)
    assert (maze.sdf(np.concatenate([starts, goals])) >= 0.5).all()
    route = maze.geodesic(goals[0], clearance=0.5).distance_at(starts[0])
    assert 10.0 <= route <= 30.0
    other = pair_set(maze, PairSetConfig(n=40, seed=6, min_route=10.0, max_route=30.0))
    assert not np.array_equal(starts, other[0])
    with pytest.raises(ValueError, match="clearance must be at least the body radius"):
        PairSetConfig(clearance=0.1)


def test_plan_validity_counts_bodies_and_swept_steps():
    maze = box_maze([0.0, -1.0, 0.2, 1.0])
    line = np.linspace([-3.0, 3.0], [3.0, 3.0], 13)  # clear of the wall by 2 m
    through = np.linspace([-3.0, 0.0], [3.0, 0.0], 13)  # crosses the wall between states
    grazing = np.linspace([-3.0, 1.1], [3.0, 1.1], 13)  # centre 0.1 m from the wall's end
    plans = np.stack([line, through, grazing])
    starts, goals = plans[:, 0], plans[:, -1]
    v = plan_validity(plans, starts, goals, maze)
    assert v["wall_safe"].tolist() == [True, False, False]
    assert v["centre_in_wall"].tolist() == [False, True, False]
    assert v["penetration_m"] == pytest.approx([0.0, R + 0.1, R - 0.1])
    assert v["route_ratio"][0] == pytest.approx(1.0)
    assert v["max_step_m"] == pytest.approx([0.5, 0.5, 0.5])
    assert v["valid"].tolist() == [True, False, False]
    slow = lambda p: {"within_limits": np.array([False, True, True])}  # noqa: E731
    assert plan_validity(plans, starts, goals, maze, dynamics=slow)["valid"].tolist() == [
        False,
        False,
        False,
    ]
    summary = validity_summary(v)
    assert summary["wall_safe_share"] == pytest.approx(1 / 3)
    assert summary["wall_safe_low"] < 1 / 3 < summary["wall_safe_high"]
    assert summary["wall_safe_long_n"] == 0  # no trip of 30 m
    assert summary["deepest_penetration_m"] == pytest.approx(R + 0.1)
    with pytest.raises(ValueError, match="NaN or inf"):
        plan_validity(plans * np.nan, starts, goals, maze)


def test_the_best_candidate_is_a_valid_one_then_the_one_with_most_clearance():
    # Two trips, three candidates each, candidate-major as the sampler tiles them.
    validity = {
        "valid": np.array([False, False, True, True, False, False]),
        "clearance_m": np.array([0.2, 0.9, 0.3, 0.5, 0.35, 0.1]),
    }
    # Trip 0: rows 0, 2, 4: 0.2 (invalid), 0.3 (valid), 0.35 (invalid) -> row 2.
    # Trip 1: rows 1, 3, 5: 0.9 (invalid), 0.5 (valid), 0.1 -> row 3.
    assert best_candidates(validity, 2, 3).tolist() == [2, 3]
    validity["valid"][:] = False  # none valid: the most clearance
    assert best_candidates(validity, 2, 3).tolist() == [4, 1]


def tiny_model() -> TrajectoryDiffusion:
    config = DiffusionConfig(n_steps=8, dim=8, dim_mults=(1, 2), knots=8, seed=0)
    torch.manual_seed(0)
    return TrajectoryDiffusion(config, 16, torch.tensor([-15.0, -15.0]), torch.tensor([15.0, 15.0]))


def test_resampling_draws_again_only_the_plans_not_yet_valid():
    maze, model = load_maze("paper"), tiny_model()
    starts, goals = pair_set(maze, PairSetConfig(n=12, seed=1, max_route=20.0))
    once, first = sample_wall_safe(model, starts, goals, maze, WallSafetyConfig(attempts=1), seed=4)
    more, again = sample_wall_safe(model, starts, goals, maze, WallSafetyConfig(attempts=3), seed=4)
    kept = first["valid"]
    assert (again["attempt"][kept] == 1).all()
    assert np.array_equal(once[kept], more[kept])  # a valid first sample is kept as it is
    # Every other trip keeps the best of its 3 samples: never worse than its first.
    assert (candidate_score(again) >= candidate_score(first)).all() and again["attempt"].max() <= 3
    assert (~kept).any()  # the untrained model leaves trips to sample again
    assert again["valid"].sum() >= first["valid"].sum()
    _, three = sample_wall_safe(
        model, starts, goals, maze, WallSafetyConfig(candidates=3, attempts=1)
    )
    assert (three["attempt"] == 1).all()
    with pytest.raises(MazeError, match=r"robot 0's goal \[0.0, 0.0\] is inside a wall"):
        sample_wall_safe(model, starts[:1], np.zeros((1, 2)), maze, WallSafetyConfig())
    with pytest.raises(ValueError, match="candidates and attempts must be >= 1"):
        WallSafetyConfig(attempts=0)


def test_the_projection_moves_only_plans_near_walls_and_only_on_its_last_steps():
    model = tiny_model()  # 8 steps, 8 control points over 16 states
    maze = box_maze([-0.5, -3.0, 0.5, 0.0])
    projection = FreeSpaceProjection(model, maze, margin=0.5, window=0.5)  # steps t < 4
    xs = torch.linspace(-3.0, 3.0, 16)
    lines = torch.stack([torch.stack([xs, torch.full_like(xs, y)], -1) for y in (2.0, -0.5)])
    control = fit_control_points(model.basis, lines, start_points=2)
    x0 = 2 * (control - model.low) / (model.high - model.low) - 1
    assert torch.equal(projection(x0, 4), torch.zeros_like(x0))  # outside its window
    moved = x0 + projection(x0, 3)
    before = maze.sdf(model.states(x0).numpy()).min(axis=1)
    after = maze.sdf(model.states(moved).numpy()).min(axis=1)
    assert after[0] == pytest.approx(before[0], abs=1e-4)  # 2 m clear: left as it was
    # Through the wall before; the refit spline (4 free control points) cannot follow the
    # moved states' 1 m bump, so it comes out shallower, not clear (-0.31 m -> -0.13 m).
    assert before[1] < -0.25 and after[1] > before[1] + 0.1


def test_a_car_drives_a_clear_plan_cleanly_and_touches_the_wall_a_plan_crosses():
    clear = np.linspace([-12.0, -13.25], [-4.0, -13.25], 176)  # the bottom corridor, 0.3 m/s
    through = np.linspace([-13.25, 0.0], [-9.0, 0.0], 176)  # into the left inner block
    runs = drive_single_plans(
        np.stack([clear, through]), np.stack([clear[-1], through[-1]]), "paper"
    )
    assert runs["clean"].tolist() == [True, False]
    assert runs["wall_contact"].tolist() == [False, True]
    assert runs["at_goal"].tolist() == [True, False]
    assert runs["tracking_error_max_m"][0] < 0.2
