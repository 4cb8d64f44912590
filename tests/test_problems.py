"""Per-robot problems: each robot its own start and goal, the formation as a shorthand."""

import numpy as np
import pytest
import torch
import yaml

from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.maze import load_maze
from mrdiff.planning.methods import PlanningConfig
from mrdiff.planning.planner import check_methods_fit, check_scenarios, plan_scenario
from mrdiff.scenarios.scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict

SWAP = """
name: swap
robots:
  - {start: [-11, -11], goal: [11, 11]}
  - {start: [11, 11], goal: [-11, -11]}
  - {start: [-11, -9], goal: [11, 9]}
"""


def test_a_problem_gives_each_robot_its_start_and_goal():
    scenario = scenario_from_dict(yaml.safe_load(SWAP))
    assert not scenario.is_formation and scenario.n_robots == 3
    np.testing.assert_array_equal(scenario.starts(), [[-11, -11], [11, 11], [-11, -9]])
    np.testing.assert_array_equal(scenario.goals(), [[11, 11], [-11, -11], [11, 9]])
    np.testing.assert_allclose(scenario.group_goal(), [11 / 3, 3.0])
    assert set(scenario.definition()) == {"name", "maze", "robots"}
    scenario.validate(load_maze("paper"))


def test_the_formation_is_the_shorthand_it_was():
    paper = load_scenario("paper")
    assert paper.is_formation and list(paper.definition()) == [
        "name",
        "start",
        "goal",
        "offsets",
        "maze",
    ]
    robots = tuple(zip(map(tuple, paper.starts()), map(tuple, paper.goals()), strict=True))
    expanded = Scenario("expanded", robots=robots)
    np.testing.assert_array_equal(expanded.starts(), paper.starts())
    np.testing.assert_array_equal(expanded.goals(), paper.goals())


def test_a_bad_problem_is_refused_with_the_robot_and_the_point():
    maze = load_maze("paper")
    close = Scenario(
        "close", robots=(((-11.0, -11.0), (11.0, 11.0)), ((-11.3, -11.0), (9.0, 11.0)))
    )
    with pytest.raises(
        ScenarioError,
        match=r"robot 0's start \[-11.0, -11.0\] is 0.300 m from robot 1's \[-11.3, -11.0\]",
    ):
        close.validate(maze)
    walled = Scenario("walled", robots=(((-11.0, -11.0), (0.0, 0.0)), ((-9.0, -11.0), (9.0, 11.0))))
    with pytest.raises(
        ScenarioError, match=r"robot 0's goal \[0.0, 0.0\] is inside a wall .* is -3.500 m"
    ):
        walled.validate(maze)
    outside = Scenario("out", robots=(((-16.0, -11.0), (11.0, 11.0)), ((-9.0, -11.0), (9.0, 11.0))))
    with pytest.raises(ScenarioError, match=r"robot 0's start \[-16.0, -11.0\] lies outside"):
        outside.validate(maze)
    with pytest.raises(ScenarioError, match="robots or a formation .* not both"):
        Scenario("both", start=(0.0, 0.0), goal=(1.0, 1.0), offsets=((0.0, 0.0),), robots=())
    with pytest.raises(ScenarioError, match=r"robot 1 must be a mapping \{start: \[x, y\]"):
        scenario_from_dict({"robots": [{"start": [0, 0], "goal": [1, 1]}, {"start": [0, 0]}]})
    with pytest.raises(ScenarioError, match="with robots .* or with start, goal, offsets"):
        scenario_from_dict({"robots": [], "start": [0, 0]})


def test_problems_plan_without_the_critic_and_refuse_the_methods_that_need_one():
    scenario = scenario_from_dict(yaml.safe_load(SWAP))
    with pytest.raises(ScenarioError, match=r"methods \['guided', 'guided_profiled'\] guide by"):
        check_methods_fit(scenario, ("baseline", "guided", "collision_cost", "guided_profiled"))
    check_methods_fit(load_scenario("paper"), ("guided",))
    torch.manual_seed(0)
    config = DiffusionConfig(knots=0, n_steps=8, dim=8, dim_mults=(1, 2), torch_threads=1)
    low, high = torch.tensor([-15.0, -15.0, -3.0, -3.0]), torch.tensor([15.0, 15.0, 3.0, 3.0])
    model = TrajectoryDiffusion(config, 16, low, high)
    methods = ("baseline", "collision_cost", "prioritized", "collision_cost_profiled")
    planning = PlanningConfig(methods=methods, repeats=2, success_repeats=2, success_methods=())
    plans = plan_scenario(model, None, scenario, planning)
    assert set(plans.method) == set(methods) and plans.agent.nunique() == 3
    last = plans[(plans.t == 15) & (plans.method == "baseline")].sort_values(["repeat", "agent"])
    np.testing.assert_allclose(last[["x", "y"]].to_numpy(), np.tile(scenario.goals(), (2, 1)))
    np.testing.assert_allclose(last[["goal_x", "goal_y"]].to_numpy(), last[["x", "y"]].to_numpy())
    with pytest.raises(ScenarioError, match="gives each robot its own goal"):
        plan_scenario(model, None, scenario, PlanningConfig(repeats=2, success_repeats=2))


def test_the_critic_is_held_to_the_team_only_by_the_methods_that_use_its_value():
    from mrdiff.critics.joint import Critic

    critic, team8 = Critic(4, hidden=8), load_scenario("team8")
    with pytest.raises(ScenarioError, match=r"'team8': the critic was trained for 4 robots; this"):
        check_methods_fit(team8, ("baseline", "guided"), critic)
    check_methods_fit(team8, ("baseline", "collision_cost_profiled"), critic)
    check_methods_fit(load_scenario("paper"), ("guided",), critic)


def test_the_scenarios_are_checked_in_one_place_before_any_plan():
    paper, swap = load_scenario("paper"), scenario_from_dict(yaml.safe_load(SWAP))
    twin = load_maze("twin")
    mazes = check_scenarios([paper, swap], ("baseline",), mazes={"swap": twin})
    assert list(mazes) == ["paper", "swap"] and mazes["swap"] is twin  # a given maze is used
    assert mazes["paper"].walls.tolist() == load_maze("paper").walls.tolist()
    with pytest.raises(ScenarioError, match=r"names must be distinct .* \['paper', 'paper'\]"):
        check_scenarios([paper, paper], ("baseline",))
    with pytest.raises(ScenarioError, match=r"'swap' gives each robot its own goal"):
        check_scenarios([paper, swap], ("guided",))
    walled = scenario_from_dict(
        {
            "name": "walled",
            "robots": [
                {"start": [0, 0], "goal": [11, 11]},
                {"start": [-11, -11], "goal": [-11, -9]},
            ],
        }
    )
    with pytest.raises(
        ScenarioError, match=r"'walled': robot 0's start \[0.0, 0.0\] is inside a wall"
    ):
        check_scenarios([walled], ("baseline",))
