"""Collision-free coordination: the segment-wise check, the Wilson interval, the separation
and place costs, re-timing along paths, and each coordination method on a two-robot case
where the baseline collides."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
import torch

from mrdiff.coordination.prioritized import prioritized_sample, priority_order
from mrdiff.coordination.retiming import RetimingConfig, path_order, retime
from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.evaluation.collisions import joint_conflicts
from mrdiff.evaluation.metrics import pair_step_distances
from mrdiff.evaluation.plans import evaluate_plans, joint_positions, success_rates, summarise
from mrdiff.evaluation.stats import wilson_interval
from mrdiff.evaluation.success import SuccessCriterion, joint_success
from mrdiff.guidance import GuidanceConfig, JointGuide
from mrdiff.guidance.place import place_cost
from mrdiff.guidance.separation import separation_cost
from mrdiff.maze import Maze
from mrdiff.planning.methods import METHOD_SPECS, METHODS, PlanningConfig
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import Scenario
from mrdiff.sim.limits import CarLimits

SEPARATION = 0.01
OPEN = Maze("open", (-15.0, -15.0, 15.0, 15.0), np.zeros((0, 4)))
H = 64


def _line(start, goal, horizon=H):
    s = np.linspace(0.0, 1.0, horizon)[:, None]
    return np.asarray(start, float) + s * (np.asarray(goal, float) - np.asarray(start, float))


def test_the_step_check_catches_a_crossing_that_no_state_shows():
    # Two robots swap places along x between two states: 2 m apart at both, 0 m midway.
    a = np.array([[-1.0, 0.0], [1.0, 0.0]])
    b = np.array([[1.0, 0.0], [-1.0, 0.0]])
    plan = np.stack([a, b])
    states = np.linalg.norm(plan[0] - plan[1], axis=-1)
    assert states.min() == pytest.approx(2.0)  # every state is apart
    _, steps = pair_step_distances(plan)
    assert steps[0, 0] == pytest.approx(0.0)
    result = joint_conflicts(plan, OPEN)
    assert not result["collision_free"]
    assert result["conflicting_pairs"] == 1 and result["first_conflict_t"] == 0
    # Offset sideways by 0.6 m the two pass at 0.6 m: free; by 0.4 m they touch.
    for offset, free in ((0.6, True), (0.4, False)):
        passing = plan.copy()
        passing[1, :, 1] = offset
        assert joint_conflicts(passing, OPEN)["collision_free"] is free
        assert joint_conflicts(passing, OPEN)["min_step_separation_m"] == pytest.approx(offset)


def test_the_closest_approach_of_a_step_by_hand():
    # Relative position from (3, 1) to (-1, 1): the closest point is (0, 1), at s = 3/4.
    plan = np.array([[[3.0, 1.0], [-1.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]]])
    _, distances = pair_step_distances(plan)
    assert distances[0, 0] == pytest.approx(1.0)
    # Moving apart: the closest approach is the first state.
    plan = np.array([[[1.0, 0.0], [2.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]])
    assert pair_step_distances(plan)[1][0, 0] == pytest.approx(1.0)


def test_a_state_inside_a_wall_is_a_conflict():
    maze = Maze("block", (-15.0, -15.0, 15.0, 15.0), np.array([[-1.0, -1.0, 1.0, 1.0]]))
    plan = np.stack([_line([-5, 0], [5, 0]), _line([-5, 5], [5, 5])])
    result = joint_conflicts(plan, maze)
    assert not result["collision_free"] and result["conflicting_pairs"] == 0
    assert 0 < result["first_conflict_t"] < H - 1


def test_wilson_interval_by_hand():
    # k = 8 of n = 10, z = 1.959964: centre (0.8 + z^2/20) / (1 + z^2/10), half-width
    # z / (1 + z^2/10) sqrt(0.016 + z^2/400).
    z = 1.959963984540054
    centre = (0.8 + z * z / 20) / (1 + z * z / 10)
    half = z / (1 + z * z / 10) * math.sqrt(0.8 * 0.2 / 10 + z * z / 400)
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(centre - half) and high == pytest.approx(centre + half)
    assert (low, high) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    # All successes: the interval reaches 1 and is not empty.
    low, high = wilson_interval(50, 50)
    assert high == pytest.approx(1.0) and low == pytest.approx(1 / (1 + z * z / 50))
    # At k = 0 the lower bound is exactly 0 (the formula's rounding would put it above the
    # rate, and a plot's error bar below zero).
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="successes <= trials"):
        wilson_interval(11, 10)


def test_separation_cost_and_its_gradient_by_hand():
    # Two robots 0.3 m apart at one state with margin 0.5: cost (0.5 - 0.3)^2 = 0.04, and the
    # gradient pushes them apart along x with magnitude 2 * 0.2 = 0.4 each.
    positions = torch.tensor([[[[0.0, 0.0]], [[0.3, 0.0]]]], requires_grad=True)  # [1, 2, 1, 2]
    cost = separation_cost(positions, 0.5)
    assert cost.item() == pytest.approx(0.04, rel=1e-4)  # up to the 1e-6 inside the root
    (gradient,) = torch.autograd.grad(cost.sum(), positions)
    assert gradient[0, 0, 0].tolist() == pytest.approx([0.4, 0.0], abs=1e-4)
    assert gradient[0, 1, 0].tolist() == pytest.approx([-0.4, 0.0], abs=1e-4)
    # A fixed plan at (0.3, 0.1) is 0.1 m from robot 1 and sqrt(0.1) m from robot 0.
    fixed = torch.tensor([[[[0.3, 0.1]]]])  # [1, 1, 1, 2]
    expected = 0.04 + 0.4**2 + (0.5 - math.sqrt(0.1)) ** 2
    assert separation_cost(positions, 0.5, fixed).item() == pytest.approx(expected, rel=1e-4)
    # Beyond the margin nothing is pushed.
    far = torch.tensor([[[[0.0, 0.0]], [[0.6, 0.0]]]])
    assert separation_cost(far, 0.5).item() == 0.0


def test_place_cost_counts_only_the_other_robots_places():
    # Robot 0 stands 0.3 m from robot 1's start (margin 0.5): (0.5 - 0.3)^2 = 0.04. Its own
    # start, where it stands, and robot 1's goal, 5 m away, add nothing; robot 1's state is
    # 0.4 m from robot 0's goal: (0.5 - 0.4)^2 = 0.01.
    positions = torch.tensor([[[[0.0, 0.0]], [[3.0, 0.4]]]], requires_grad=True)  # [1, 2, 1, 2]
    places = torch.tensor([[[0.0, 0.0], [3.0, 0.0]], [[0.3, 0.0], [5.0, 5.0]]])  # [2, 2, 2]
    cost = place_cost(positions, places, 0.5)
    assert cost.item() == pytest.approx(0.05, rel=1e-4)
    (gradient,) = torch.autograd.grad(cost.sum(), positions)
    assert gradient[0, 0, 0].tolist() == pytest.approx([0.4, 0.0], abs=1e-4)  # ascent: away
    assert gradient[0, 1, 0].tolist() == pytest.approx([0.0, -0.2], abs=1e-4)
    with pytest.raises(ValueError, match="places are given for 3 robots, the plans have 2"):
        place_cost(positions, torch.zeros(3, 2, 2), 0.5)


@pytest.mark.parametrize("kind", ["delay", "profile"])
def test_retiming_resolves_a_crossing_along_the_same_paths(kind):
    # Two robots cross at the origin at the same time: the later one in the order waits.
    plan = np.stack([_line([-5, 0], [5, 0]), _line([0, -4], [0, 4])])
    assert not joint_conflicts(plan, OPEN)["collision_free"]
    assert list(path_order(plan)) == [1, 0]  # the shorter path (8 m) leads
    timed, unresolved = retime(plan, RetimingConfig(kind=kind))
    assert unresolved == 0
    assert joint_conflicts(timed, OPEN)["collision_free"]
    np.testing.assert_allclose(timed[:, 0], plan[:, 0])  # starts and goals stay exact
    np.testing.assert_allclose(timed[:, -1], plan[:, -1])
    np.testing.assert_allclose(timed[1], plan[1], atol=1e-9)  # the leader keeps its timing
    # The paths stay the paths: every state of robot 0 lies on the x axis, in order.
    assert np.abs(timed[0, :, 1]).max() < 1e-9 and (np.diff(timed[0, :, 0]) >= -1e-9).all()
    steps = np.linalg.norm(np.diff(timed, axis=1), axis=-1)
    assert steps.max() <= RetimingConfig().max_step + 1e-9
    assert (steps.max(axis=1) / np.median(steps, axis=1)).max() <= 3.0


def test_retiming_reports_a_head_on_swap_it_cannot_resolve():
    # On one line in opposite directions no timing keeps the two apart.
    plan = np.stack([_line([-5, 0], [5, 0]), _line([5, 0], [-5, 0])])
    timed, unresolved = retime(plan, RetimingConfig(restarts=1))
    assert unresolved == 1
    assert not joint_conflicts(timed, OPEN)["collision_free"]


def test_retiming_config_errors_name_the_value():
    with pytest.raises(ValueError, match="kind must be one of"):
        RetimingConfig(kind="teleport")
    with pytest.raises(ValueError, match="max_step must be positive, got 0"):
        RetimingConfig(max_step=0)
    with pytest.raises(ValueError, match="resolution 0.5 m must not exceed max_step 0.42"):
        RetimingConfig(resolution=0.5)


def test_priority_order_puts_the_leaders_first():
    starts = np.array([[-1.5, 0.0], [0.0, 1.5], [1.5, 0.0], [0.0, -1.5]])
    assert list(priority_order(starts, np.array([10.0, 0.0]))) == [2, 1, 3, 0]


def _straight_line_model(horizon: int = H) -> TrajectoryDiffusion:
    """A model whose predicted clean plan is the constant-speed line from start to goal (its
    network's last layer is zero and it predicts the offset from that line)."""
    torch.manual_seed(0)
    config = DiffusionConfig(
        knots=16, n_steps=16, dim=8, dim_mults=(1, 2), line_residual=True, torch_threads=1
    )
    model = TrajectoryDiffusion(
        config, horizon, torch.tensor([-15.0, -15.0]), torch.tensor([15.0, 15.0])
    )
    with torch.no_grad():
        for parameter in model.model.final[-1].parameters():
            parameter.zero_()
    return model


STARTS = torch.tensor([[-4.0, 0.1], [4.0, -0.1]])
GOALS = torch.tensor([[4.0, 0.1], [-4.0, -0.1]])
"""Two robots swap places head-on along x, 0.2 m apart sideways: the straight lines collide."""


def _conflicts(plans: torch.Tensor) -> dict:
    return joint_conflicts(plans[..., :2].numpy(), OPEN)


def test_the_baseline_collides_head_on():
    model = _straight_line_model()
    plans = model.sample(STARTS, GOALS, seed=0)
    assert not _conflicts(plans)["collision_free"]


def test_collision_cost_guidance_passes_head_on():
    model = _straight_line_model()
    config = GuidanceConfig(scale=0.0, window=1.0, separation_scale=SEPARATION)
    guide = JointGuide(model, config, n_robots=2)
    plans = model.sample(STARTS, GOALS, seed=0, guide=guide)
    assert _conflicts(plans)["collision_free"], _conflicts(plans)
    np.testing.assert_allclose(plans[:, -1].numpy(), GOALS.numpy())


def test_the_place_term_keeps_a_path_off_another_robots_goal():
    # Robot 0 drives along y = 0.1 across robot 1's goal at the origin; robot 1 arrives there
    # from below. Unguided, robot 0 runs over the place where robot 1 will stand.
    model = _straight_line_model()
    starts = torch.tensor([[-4.0, 0.1], [0.0, -4.0]])
    goals = torch.tensor([[4.0, 0.1], [0.0, 0.0]])
    places = torch.stack([starts, goals], dim=1)
    config = GuidanceConfig(scale=0.0, window=1.0, place_scale=SEPARATION, place_margin=0.8)
    guide = JointGuide(model, config, n_robots=2, places=places)
    plans = model.sample(starts, goals, seed=0, guide=guide)[..., :2]
    alone = model.sample(starts, goals, seed=0)[..., :2]

    def gap(plan):  # robot 0's closest approach to robot 1's goal
        return plan[0].sub(goals[1]).norm(dim=-1).min().item()

    assert gap(alone) < 0.15
    assert gap(plans) > 0.6
    np.testing.assert_allclose(plans[:, -1].numpy(), goals.numpy(), atol=1e-5)
    with pytest.raises(ValueError, match=r"needs places \[2, P, 2\], one row per robot; got None"):
        JointGuide(model, config, n_robots=2)


def test_prioritized_sampling_passes_head_on():
    model = _straight_line_model()
    config = GuidanceConfig(scale=0.0, window=1.0, separation_scale=SEPARATION)
    generator = torch.Generator().manual_seed(0)
    noise = torch.randn(2, model.length, model.state_dim, generator=generator)
    steps = torch.randn(model.config.n_steps, *noise.shape, generator=generator)
    plans = prioritized_sample(
        model,
        STARTS,
        GOALS,
        n_robots=2,
        order=np.array([0, 1]),
        guidance=config,
        maze=None,
        initial_noise=noise,
        step_noise=steps,
    )
    assert _conflicts(plans)["collision_free"], _conflicts(plans)
    # The first robot is planned alone: it keeps the unguided sample of the same noise.
    alone = model.sample(STARTS, GOALS, initial_noise=noise, step_noise=steps)
    np.testing.assert_allclose(plans[0].numpy(), alone[0].numpy(), atol=1e-5)
    assert not _conflicts(alone)["collision_free"]


def _tiny_model() -> TrajectoryDiffusion:
    torch.manual_seed(0)
    config = DiffusionConfig(knots=0, n_steps=8, dim=8, dim_mults=(1, 2), torch_threads=1)
    low, high = torch.tensor([-15.0, -15.0, -3.0, -3.0]), torch.tensor([15.0, 15.0, 3.0, 3.0])
    return TrajectoryDiffusion(config, 16, low, high)


def _length(plan: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(plan, axis=1), axis=-1).sum(axis=1)


def test_every_method_plans_through_plan_scenario_and_the_retimed_keep_their_paths():
    scenario = Scenario("pair", start=(-5.0, 0.0), goal=(5.0, 0.0), offsets=((0, 0.6), (0, -0.6)))
    methods = tuple(m for m in METHODS if not METHOD_SPECS[m].value)  # no critic here
    config = PlanningConfig(
        methods=methods,
        repeats=2,
        success_repeats=3,
        success_methods=methods,
        guidance=dataclasses.replace(PlanningConfig().guidance, separation_scale=0.01),
        attempts=1,  # each plan from its repeat's own noise, so the sources compare
    )
    plans = plan_scenario(_tiny_model(), None, scenario, config, maze=OPEN)
    assert set(plans.method) == set(methods)
    assert len(plans) == len(methods) * 3 * 2 * 16  # methods x plans x robots x H
    assert plans.groupby("repeat").paired.first().tolist() == [True, True, False]
    joint = joint_positions(plans)
    for method in methods:
        source = "collision_cost" if METHOD_SPECS[method].separation else "baseline"
        if METHOD_SPECS[method].sampler == "prioritized":
            source = "prioritized"
        for repeat in range(3):
            timed, sampled = joint[("pair", method, repeat)], joint[("pair", source, repeat)]
            np.testing.assert_allclose(timed[:, [0, -1]], sampled[:, [0, -1]], atol=1e-5)
            # Re-timing moves a robot along its own path: no longer than it (a step
            # that skips a corner of the polyline cuts it).
            assert (_length(timed) <= _length(sampled) + 1e-4).all()
    metrics = evaluate_plans(plans)
    summary = summarise(metrics)
    assert {"success", "success_low", "success_high", "max_step_ratio"} <= set(summary.columns)
    assert (summary.plans == 3).all()
    rates = summary.set_index("method")
    assert rates.success.between(0, 1).all() and (rates.success_low <= rates.success).all()


def test_a_repeat_is_the_same_plan_however_many_repeats_share_its_batch():
    scenario = Scenario("pair", start=(-5.0, 0.0), goal=(5.0, 0.0), offsets=((0, 0.6), (0, -0.6)))
    model = _tiny_model()

    def baseline(plans: int):
        config = PlanningConfig(
            methods=("baseline",), repeats=2, success_repeats=plans, success_methods=("baseline",)
        )
        table = plan_scenario(model, None, scenario, config, maze=OPEN)
        return table[table.repeat < 2][["x", "y"]].to_numpy()

    np.testing.assert_array_equal(baseline(2), baseline(5))


def test_a_plan_that_fails_the_criterion_is_sampled_again_and_the_rest_stay():
    # The untrained tiny model's plans wander: some of the pair's joint plans fail by pair or
    # wall (the car's limits lifted: no untrained plan keeps them).
    free = CarLimits(top_speed=1e3, accel_from_rest=1e3, braking=1e3, lateral=1e3)
    criterion = SuccessCriterion(limits=free)
    scenario = Scenario("pair", start=(-5.0, 0.0), goal=(5.0, 0.0), offsets=((0, 0.3), (0, -0.3)))
    model = _tiny_model()

    def baseline(attempts: int) -> pd.DataFrame:
        config = PlanningConfig(
            methods=("baseline",),
            repeats=8,
            success_repeats=8,
            success_methods=("baseline",),
            attempts=attempts,
            retried_methods=("baseline",),
            criterion=criterion,
        )
        plans = plan_scenario(model, None, scenario, config, maze=OPEN)
        joint = joint_positions(plans)  # evaluate_plans measures in the scenario's maze
        goals = scenario.goals()
        verdict = {
            r: joint_success(joint[("pair", "baseline", r)], goals, OPEN, criterion=criterion)
            for r in range(8)
        }
        metrics = evaluate_plans(plans).sort_values("repeat", ignore_index=True)
        return metrics.assign(passes=[verdict[r]["success"] for r in metrics.repeat])

    once, thrice = baseline(1), baseline(3)
    redone = ~once.passes
    assert (once.attempt == 0).all() and redone.any() and not redone.all()
    # The plans that passed stay as they were; the others took more samples, and a later one
    # is kept only when it gets further through the criterion.
    keep = ["r_agent", "min_separation_m", "path_length_m"]
    pd.testing.assert_frame_equal(thrice[~redone][keep], once[~redone][keep])
    assert (thrice.attempt[~redone] == 0).all()
    assert (thrice.plan_seconds[redone] > thrice.plan_seconds[~redone].max()).all()
    assert (thrice.passes >= once.passes).all() and thrice.passes.sum() > once.passes.sum()
    assert (thrice.attempt[thrice.passes & redone] > 0).all()
    rates = success_rates(thrice).iloc[0]
    assert rates.plan_seconds_max == thrice.plan_seconds.max()


def test_attempt_config_errors_name_the_value():
    with pytest.raises(ValueError, match=r"attempts must be >= 1 \(1: a single sample\), got 0"):
        PlanningConfig(attempts=0)
    with pytest.raises(ValueError, match=r"retried_methods must be of .*got \['greedy'\]"):
        PlanningConfig(retried_methods=("greedy",))
