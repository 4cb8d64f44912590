import numpy as np
import pandas as pd
import pytest
import torch

from mrdiff.critics.joint import Critic
from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.diffusion.schedule import NoiseSchedule
from mrdiff.evaluation.metrics import RHO_AGENT, RHO_OBS, interference
from mrdiff.evaluation.plans import evaluate_plans, summarise
from mrdiff.guidance import GuidanceConfig, JointGuide, clip_per_state
from mrdiff.joint_state import block_dim
from mrdiff.maze import Maze, load_maze
from mrdiff.planning.methods import PlanningConfig
from mrdiff.planning.planner import PLAN_SCHEMA, plan_scenario, plan_scenarios
from mrdiff.scenarios.scenario import Scenario, ScenarioError, load_scenario

OPEN = Maze("open", (-15.0, -15.0, 15.0, 15.0), np.zeros((0, 4)))
HORIZON = 16


def _model(seed: int = 0) -> TrajectoryDiffusion:
    torch.manual_seed(seed)
    config = DiffusionConfig(knots=0, n_steps=8, dim=8, dim_mults=(1, 2), torch_threads=1)
    low, high = torch.tensor([-15.0, -15.0, -3.0, -3.0]), torch.tensor([15.0, 15.0, 3.0, 3.0])
    return TrajectoryDiffusion(config, HORIZON, low, high)


def _formation_x_critic(n: int = 4) -> Critic:
    """V(s) = robot 0's formation error along x: (p_0 - centroid - o_0)_x."""
    critic = Critic(n, hidden=8)
    linear = torch.nn.Linear(critic.state_dim, 1)
    with torch.no_grad():
        linear.weight.zero_()
        linear.bias.zero_()
        linear.weight[0, 0] = 1.0  # block 0, feature 0
    critic.net = linear
    return critic


def test_rates_against_a_hand_count():
    # Robot 0 rests at the origin; robot 1 is 0.3, 0.6, 0.4, 1.0 m away: 2 of 4 steps close.
    p0 = np.zeros((4, 2))
    p1 = np.array([[0.3, 0], [0.6, 0], [0.4, 0], [1.0, 0]])
    m = interference(np.stack([p0, p1]), np.array([[0, 0], [1.0, 0]]), OPEN)
    assert m["r_agent"] == pytest.approx(50.0)
    assert m["min_separation_m"] == pytest.approx(0.3)
    assert m["goal_error_m"] == pytest.approx(0.0)
    assert m["path_length_m"] == pytest.approx((0.3 + 0.2 + 0.6) / 2)
    # A third robot far away is never close: its T_agent is 0, R_agent = 100 (2 + 2 + 0) / 12.
    p2 = np.full((4, 2), 5.0)
    m3 = interference(np.stack([p0, p1, p2]), np.zeros((3, 2)), OPEN)
    assert m3["r_agent"] == pytest.approx(100 * 4 / 12)
    assert RHO_AGENT == pytest.approx(0.508)


def test_wall_grazing_gives_the_hand_computed_r_obs():
    # Robot 0 is 0.2 m from the right boundary at one of 4 steps (< rho_obs), else far.
    p0 = np.array([[0.0, 0], [14.8, 0], [10.0, 0], [0.0, 0]])
    p1 = np.full((4, 2), -5.0)
    m = interference(np.stack([p0, p1]), np.zeros((2, 2)), OPEN)
    assert m["r_obs"] == pytest.approx(100 * (1 / 4 + 0) / 2)
    maze = load_maze("paper")  # and a wall inside the maze: the core's face at x = 3.5
    grazing = np.array([[[3.5 + RHO_OBS - 0.01, 0.0]] * 4, [[0.0, -5.5]] * 4])
    assert interference(grazing, np.zeros((2, 2)), maze)["r_obs"] == pytest.approx(50.0)
    assert interference(grazing, np.zeros((2, 2)), maze)["in_wall_pct"] == 0.0  # sdf > 0
    # One state of robot 0 inside the core (sdf < 0): one robot of two enters a wall.
    inside = grazing.copy()
    inside[0, 2] = [3.0, 0.0]
    assert interference(inside, np.zeros((2, 2)), maze)["in_wall_pct"] == pytest.approx(50.0)


def test_value_gradient_equals_the_hand_derivative():
    model, n = _model(), 4
    critic = _formation_x_critic(n)
    config = GuidanceConfig(scale=2.0, window=1.0)
    guide = JointGuide(
        model, config, n_robots=n, critic=critic, target=torch.zeros(2), offsets=torch.zeros(n, 2)
    )
    x = torch.randn(2 * n, HORIZON, 4)
    gradient = guide(x, 3)
    # dV/dp_0x = (1 - 1/N) / H, dV/dp_jx = -1 / (N H); times lambda and d p / d x_norm = 15.
    expected = torch.zeros_like(x)
    per_robot = torch.tensor([1 - 1 / n] + [-1 / n] * (n - 1)) / HORIZON
    expected[..., 0] = (2.0 * 15.0 * per_robot.repeat(2))[:, None]
    torch.testing.assert_close(gradient, expected)
    assert block_dim(n) == 12


def _one_reverse_step(config: GuidanceConfig, t: int):
    """One reverse step of 4 robots with and without a guide of the linear critic, from the
    same x_t and noise: (guide, x_t, plain, guided, mask of the generated entries)."""
    model, n = _model(), 4
    guide = JointGuide(
        model,
        config,
        n_robots=n,
        critic=_formation_x_critic(n),
        target=torch.zeros(2),
        offsets=torch.zeros(n, 2),
    )
    cond = model.condition(torch.randn(n, 2), torch.randn(n, 2))
    x = model.inpaint(torch.randn(n, HORIZON, 4), cond)
    noise = torch.randn_like(x)
    plain = model.reverse_step(x, t, cond, noise)
    guided = model.reverse_step(x, t, cond, noise, guide)
    return guide, x, plain, guided, model._free_mask().bool().expand_as(x)


def test_one_guided_step_is_mu_plus_lambda_sigma_gradient():
    t = 5
    config = GuidanceConfig(scale=3.0, window=1.0, space="noisy", ascent_steps=1)
    guide, x, plain, guided, free = _one_reverse_step(config, t)
    expected = guide.model.schedule.posterior_variance[t] * guide(x, t)
    torch.testing.assert_close((guided - plain)[free], expected[free])
    torch.testing.assert_close(guided[~free], plain[~free])  # re-inpainted


def test_a_clean_space_step_shifts_the_predicted_plan_by_lambda_gradient():
    t = 5
    config = GuidanceConfig(scale=3.0, window=1.0, space="clean")
    guide, x, plain, guided, free = _one_reverse_step(config, t)
    # The linear critic's gradient is the same at every plan, so the shift of tau_0 is
    # guide(x) and the mean moves by the posterior's tau_0 coefficient times it (no Sigma_t).
    expected = guide.model.schedule.coef_x0[t] * guide(x, t)
    torch.testing.assert_close((guided - plain)[free], expected[free])
    torch.testing.assert_close(guided[~free], plain[~free])
    # Why: late in the paper's 256 cosine steps the mean's guide term, Sigma_t, is ~200x
    # smaller than the clean plan's share of the mean (hand values of the schedule).
    paper = NoiseSchedule(256, "cosine")
    assert paper.coef_x0[10] == pytest.approx(0.1513, abs=1e-4)
    assert paper.posterior_variance[10] == pytest.approx(7.91e-4, rel=1e-3)
    with pytest.raises(ValueError, match=r"space must be one of \('noisy', 'clean'\), got 'x0'"):
        GuidanceConfig(space="x0")


def test_window_and_clipping():
    model = _model()
    guide = JointGuide(
        model,
        GuidanceConfig(scale=1.0, window=0.25),
        n_robots=4,
        critic=_formation_x_critic(),
        target=torch.zeros(2),
        offsets=torch.zeros(4, 2),
    )
    x = torch.randn(4, HORIZON, 4)
    assert guide(x, 2).abs().sum() == 0  # t >= 0.25 * 8 = 2 is not guided
    assert guide(x, 1).abs().sum() > 0
    g = torch.tensor([[[3.0, 4.0], [0.3, 0.4]]])
    torch.testing.assert_close(clip_per_state(g, 1.0), torch.tensor([[[0.6, 0.8], [0.3, 0.4]]]))


def test_clearance_term_pushes_states_away_from_a_wall():
    model = _model()
    guide = JointGuide(model, GuidanceConfig(scale=0.0, clearance_scale=1.0), n_robots=2, maze=OPEN)
    physical = torch.zeros(2, HORIZON, 4)
    physical[0, :, 0] = 14.8  # 0.2 m from the right boundary: pushed left (-x)
    gradient = guide(model.normalise(physical), 0)
    assert (gradient[0, :, 0] < 0).all() and (gradient[0, :, 1:] == 0).all()
    assert (gradient[1] == 0).all()  # the robot at the centre is far from every wall


def test_guidance_config_errors_name_the_field():
    with pytest.raises(ValueError, match="guidance scale lambda must be >= 0, got -1"):
        GuidanceConfig(scale=-1)
    with pytest.raises(ValueError, match=r"window must be in \[0, 1\], got 1.5"):
        GuidanceConfig(window=1.5)
    with pytest.raises(ValueError, match="trained for 4 robots; this plan has 3"):
        JointGuide(
            _model(),
            GuidanceConfig(),
            n_robots=3,
            critic=_formation_x_critic(4),
            target=torch.zeros(2),
            offsets=torch.zeros(3, 2),
        )
    with pytest.raises(ValueError, match="methods must be a non-empty subset"):
        PlanningConfig(methods=("baseline", "magic"))
    # Each weight has one home, guidance; a method that names a term needs its weight.
    with pytest.raises(
        ValueError, match=r"\['guided_clearance'\] use the clearance term, but guidance.clear"
    ):
        PlanningConfig(methods=("guided", "guided_clearance"), guidance=GuidanceConfig())
    with pytest.raises(ValueError, match=r"use the places term, but guidance.place_scale is 0"):
        PlanningConfig(methods=("guided_profiled",), guidance=GuidanceConfig(clearance_scale=0.1))
    # The methods with the separation cost take their wall weight from
    # separation_clearance_scale, so they need it, not guidance.clearance_scale.
    separated = PlanningConfig(methods=("collision_cost",), guidance=GuidanceConfig(
        separation_scale=0.1, place_scale=0.1
    ))  # fmt: skip
    assert separated.guide_config("collision_cost").clearance_scale == 0.003
    with pytest.raises(ValueError, match=r"\['prioritized'\] use the clearance term, but sepa"):
        PlanningConfig(methods=("prioritized",), separation_clearance_scale=0.0)
    with pytest.raises(ValueError, match="separation_clearance_scale must be >= 0, got -1"):
        PlanningConfig(separation_clearance_scale=-1)
    with pytest.raises(ValueError, match="place_scale must be >= 0, got -1"):
        GuidanceConfig(place_scale=-1)
    with pytest.raises(ValueError, match="place_margin must be positive, got 0"):
        GuidanceConfig(place_margin=0)
    with pytest.raises(ValueError, match="success_repeats must be >= repeats"):
        PlanningConfig(repeats=10, success_repeats=5)
    walls_and_places = GuidanceConfig(clearance_scale=0.1, place_scale=0.1)
    with pytest.raises(ValueError, match=r"\['collision_cost'\] use the separation term, but"):
        PlanningConfig(methods=("baseline", "collision_cost"), guidance=walls_and_places)


def test_scenario_validation_names_the_robot_and_the_point():
    maze = load_maze("paper")
    paper = load_scenario("paper")
    paper.validate(maze)
    assert paper.n_robots == 4 and paper.starts()[0].tolist() == [-9.5, -11.0]
    # Robot 0 starts inside the core [-3.5, 3.5]^2, 1 m from its face.
    bad = Scenario("bad", start=(-5.5, 0.0), goal=(5.5, 0.0), offsets=((3.0, 0.0), (-1.0, 0.0)))
    with pytest.raises(
        ScenarioError, match=r"robot 0's start \[-2.5, 0.0\] is inside a wall .* is -1.000 m"
    ):
        bad.validate(maze)
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'; shipped scenarios"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario("missing/scenario.yaml")


def test_baseline_and_guided_share_their_noise():
    model, scenario = _model(), load_scenario("paper")
    critic = _formation_x_critic()
    unguided = PlanningConfig(
        methods=("baseline", "guided"),
        repeats=2,
        success_repeats=2,
        guidance=GuidanceConfig(scale=0.0),
    )
    plans = plan_scenario(model, critic, scenario, unguided)
    base, guided = (plans[plans.method == m][["x", "y"]].to_numpy() for m in ("baseline", "guided"))
    np.testing.assert_array_equal(base, guided)  # lambda = 0: the very same samples
    steered = PlanningConfig(
        methods=("baseline", "guided"),
        repeats=2,
        success_repeats=2,
        guidance=GuidanceConfig(scale=50.0),
    )
    plans = plan_scenario(model, critic, scenario, steered)
    base2, guided2 = (
        plans[plans.method == m][["x", "y"]].to_numpy() for m in ("baseline", "guided")
    )
    np.testing.assert_array_equal(base, base2)
    assert np.abs(guided2 - base2).max() > 1e-3


def test_custom_maze_and_scenario_files_run_through_planning(tmp_path):
    (tmp_path / "hall.yaml").write_text(
        "name: hall\narena: [-6, -3, 6, 3]\nwalls:\n  - [-0.5, -3, 0.5, -1]\n"
    )
    (tmp_path / "pass.yaml").write_text(
        f"name: pass\nmaze: {tmp_path / 'hall.yaml'}\nstart: [-4, 0]\ngoal: [4, 0]\n"
        "offsets: [[0, 1], [0, -1]]\n"
    )
    scenario = load_scenario(tmp_path / "pass.yaml")
    model, critic = _model(), _formation_x_critic(2)
    config = PlanningConfig(
        methods=("baseline", "guided", "guided_clearance"),
        repeats=3,
        success_repeats=3,
        guidance=GuidanceConfig(clearance_scale=1.0),
    )
    plans = plan_scenario(model, critic, scenario, config)
    assert set(PLAN_SCHEMA.names) <= set(plans.columns)
    assert len(plans) == 3 * 3 * 2 * HORIZON  # methods x repeats x robots x H
    metrics = evaluate_plans(plans)
    assert len(metrics) == 9 and set(metrics.method) == {"baseline", "guided", "guided_clearance"}
    assert (metrics.goal_error_m < 1e-5).all()  # the goals are inpainted
    assert (metrics.r_agent >= 0).all() and (metrics.r_obs <= 100).all()
    summary = summarise(metrics)
    assert summary.loc[summary.method == "baseline", "r_agent_delta"].item() == 0.0
    by_method = summary.set_index("method")
    base = by_method.loc["baseline", "r_agent_mean"]
    for method in ("guided", "guided_clearance"):
        mean = metrics[metrics.method == method].r_agent.mean()
        assert by_method.loc[method, "r_agent_delta"] == pytest.approx(mean - base)
        if base > 0:
            assert by_method.loc[method, "r_agent_relative"] == pytest.approx((mean - base) / base)
    # Robots start 2 m apart on the hall's axis and a wall stub reaches y = -1.
    bad = Scenario("stub", start=(0.0, 0.0), goal=(4.0, 0.0), offsets=((0.0, 1.0), (0.0, -1.2)))
    with pytest.raises(ScenarioError, match="robot 1's start"):
        plan_scenario(model, critic, bad, config, maze=load_maze(tmp_path / "hall.yaml"))


def test_metric_rows_match_the_per_plan_function():
    model = _model()
    plans = plan_scenario(
        model,
        None,
        load_scenario("ring"),
        PlanningConfig(methods=("baseline",), repeats=2, success_repeats=2),
    )
    metrics = evaluate_plans(plans)
    one = plans[(plans.repeat == 1)].sort_values(["agent", "t"])
    positions = one[["x", "y"]].to_numpy().reshape(4, HORIZON, 2)
    expected = interference(positions, load_scenario("ring").goals(), load_maze("paper"))
    row = metrics[metrics.repeat == 1].iloc[0]
    for key, value in expected.items():
        assert row[key] == pytest.approx(value)
    assert isinstance(plans, pd.DataFrame) and RHO_OBS == pytest.approx(0.254)


def test_a_diverging_guide_is_an_error_not_a_zero_rate():
    model, scenario = _model(), load_scenario("paper")
    wild = PlanningConfig(
        methods=("guided_clearance",),
        repeats=1,
        success_repeats=1,
        guidance=GuidanceConfig(scale=0.0, clearance_scale=1e30),
    )
    with pytest.raises(ValueError, match="diverged .* max_gradient"):
        plan_scenario(model, _formation_x_critic(), scenario, wild)
    with pytest.raises(ValueError, match="NaN or inf"):
        interference(np.full((2, 3, 2), np.nan), np.zeros((2, 2)), OPEN)


def test_every_scenario_is_checked_before_the_first_plan():
    """A team of 8 with the 4-robot joint critic is refused, naming the scenario and the
    way out, before `paper` (listed first) is planned; without the value term it plans."""
    model, scenarios = _model(), [load_scenario("paper"), load_scenario("team8")]
    config = PlanningConfig(methods=("baseline", "guided"), repeats=1, success_repeats=1)
    done = []
    with pytest.raises(ScenarioError) as info:
        plan_scenarios(model, Critic(4, hidden=8), scenarios, config, progress=done.append)
    message = str(info.value)
    assert "scenario 'team8': the critic was trained for 4 robots; this plan has 8" in message
    assert "critic: set" in message and done == []
    baseline = PlanningConfig(methods=("baseline",), repeats=1, success_repeats=1)
    plans = plan_scenarios(model, Critic(4, hidden=8), scenarios, baseline)
    assert plans.groupby("scenario").agent.nunique().to_dict() == {"paper": 4, "team8": 8}
    with pytest.raises(ScenarioError, match=r"names must be distinct .*\['paper', 'paper'\]"):
        plan_scenarios(model, None, [scenarios[0], scenarios[0]], baseline)
