import numpy as np
import pytest

from mrdiff.evaluation.oracle import oracle_metrics, oracle_plans, route_plan, shortest_route
from mrdiff.maze import Maze, load_maze
from mrdiff.scenarios.scenario import load_scenario


def test_route_plan_timings_on_a_hand_polyline():
    line = np.array([[0.0, 0.0], [4.0, 0.0], [10.0, 0.0]])
    span = route_plan(line, 11, "span")
    np.testing.assert_allclose(span[:, 0], np.arange(11.0))  # 1 m a step, arriving at t = 10
    rest = route_plan(line, 8, "rest", step=3.0)
    np.testing.assert_allclose(rest[:, 0], [0, 3, 6, 9, 10, 10, 10, 10])  # then held
    np.testing.assert_array_equal(span[:, 1], 0.0)
    with pytest.raises(ValueError, match=r"timing must be one of \('rest', 'span'\), got 'slow'"):
        route_plan(line, 8, "slow")


def test_shortest_route_ends_exactly_and_keeps_clear_of_walls():
    maze = load_maze("paper")
    route = shortest_route(maze, [-11.0, -11.0], [11.0, 11.0])
    np.testing.assert_array_equal(route[0], [-11.0, -11.0])
    np.testing.assert_array_equal(route[-1], [11.0, 11.0])
    assert maze.sdf(route).min() > 0.2  # 0.3 m on the grid, less where smoothing cuts a corner
    # The one shortest route runs along the bottom corridor, right of the walled-up core.
    assert (route[:, 0] > route[:, 1]).mean() > 0.5


def test_no_route_is_a_clear_error():
    split = Maze(name="split", arena=(0, 0, 10, 10), walls=np.array([[4.0, 0.0, 6.0, 10.0]]))
    with pytest.raises(ValueError, match="maze 'split': no route from"):
        shortest_route(split, [2.0, 5.0], [8.0, 5.0])


def test_the_shipped_maze_shares_one_route_and_twin_splits_it():
    """The maze's design claim: on `paper` the robots share a route, so spanning the
    horizon makes them interfere; on `twin` the cross splits 2-2 around the core."""
    scenario = load_scenario("paper")
    rate = {
        (name, timing): oracle_metrics(
            load_maze(name), scenario.starts(), scenario.goals(), horizon=176, timing=timing
        )["r_agent"]
        for name in ("paper", "twin")
        for timing in ("rest", "span")
    }
    assert rate["paper", "span"] >= 40.0
    assert rate["paper", "rest"] == rate["twin", "rest"] == rate["twin", "span"] == 0.0
    plans = oracle_plans(
        load_maze("paper"), scenario.starts(), scenario.goals(), horizon=176, timing="span"
    )
    np.testing.assert_array_equal(plans[:, -1], scenario.goals())


def test_the_validation_variant_of_paper_shares_its_route_from_other_places():
    """`convoy` (a validation scenario) can show the effect guidance removes: its robots
    share the route too, from starts and goals none of which is a `paper` robot's."""
    convoy, paper = load_scenario("convoy"), load_scenario("paper")
    assert convoy.maze == paper.maze and convoy.n_robots == paper.n_robots
    for ours, theirs in ((convoy.starts(), paper.starts()), (convoy.goals(), paper.goals())):
        gaps = np.linalg.norm(ours[:, None] - theirs[None], axis=-1)
        assert gaps.min() > 0.3
    metrics = oracle_metrics(
        load_maze("paper"), convoy.starts(), convoy.goals(), horizon=176, timing="span"
    )
    assert metrics["r_agent"] >= 40.0


@pytest.mark.parametrize(
    "name, variant", [("team8", "convoy8"), ("team16", "convoy16"), ("team16", "block16")]
)
def test_the_team_scenarios_and_their_validation_variants(name, variant):
    """8 and 16 robots about 1.5 m apart on `paper`'s shared route, and for each a
    validation variant of the same size from other places whose oracle interferes too."""
    team, other = load_scenario(name), load_scenario(variant)
    assert team.n_robots == other.n_robots == int(name.removeprefix("team"))
    assert team.maze == other.maze == "paper"
    maze = load_maze("paper")
    for scenario in (team, other):
        scenario.validate(maze)
        places = np.asarray(scenario.offsets)
        gaps = np.linalg.norm(places[:, None] - places[None], axis=-1) + np.eye(len(places)) * 9
        assert gaps.min() == pytest.approx(1.5, abs=0.01)
        metrics = oracle_metrics(
            maze, scenario.starts(), scenario.goals(), horizon=176, timing="span"
        )
        assert metrics["r_agent"] >= 40.0
    for ours, theirs in ((other.starts(), team.starts()), (other.goals(), team.goals())):
        assert np.linalg.norm(ours[:, None] - theirs[None], axis=-1).min() > 0.3
