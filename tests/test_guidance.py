"""The guide as a weighted sum of terms: each term's plans, linearity, zero weights."""

import numpy as np
import torch

from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.guidance import GuidanceConfig, Guide, JointGuide
from mrdiff.maze import Maze

HORIZON = 16
NOISY = GuidanceConfig(window=1.0, space="noisy", ascent_steps=1)


def _model() -> TrajectoryDiffusion:
    torch.manual_seed(0)
    config = DiffusionConfig(knots=0, n_steps=8, dim=8, dim_mults=(1, 2), torch_threads=1)
    low, high = torch.tensor([-15.0, -15.0, -3.0, -3.0]), torch.tensor([15.0, 15.0, 3.0, 3.0])
    return TrajectoryDiffusion(config, HORIZON, low, high)


class EastTerm:
    """J = sum of every state's x (m): its gradient in x_norm is 15 per state (30 m / 2)."""

    acts_on = "robots"

    def __init__(self):
        self.shapes = []

    def __call__(self, plans: torch.Tensor) -> torch.Tensor:
        self.shapes.append(tuple(plans.shape))
        return plans[..., 0].sum()


class GatherTerm:
    """J = -sum over the team's timesteps of the robots' squared spread along y."""

    def __init__(self):
        self.shapes = []

    def __call__(self, joint: torch.Tensor) -> torch.Tensor:
        self.shapes.append(tuple(joint.shape))
        return -(joint[..., 1] - joint[..., 1].mean(dim=1, keepdim=True)).square().sum()


def test_a_robot_term_gets_each_robots_plan_and_a_team_term_the_joint_plans():
    model, east, gather = _model(), EastTerm(), GatherTerm()
    guide = Guide(model, NOISY, [(1.0, east), (1.0, gather)], n_robots=3)
    guide(torch.randn(6, HORIZON, 4), 2)  # 2 repeats of 3 robots
    assert east.shapes == [(6, HORIZON, 2)] and gather.shapes == [(2, 3, HORIZON, 2)]


def test_the_guide_is_the_weighted_sum_of_its_terms_gradients():
    model, x = _model(), torch.randn(6, HORIZON, 4)
    east = Guide(model, NOISY, [(2.0, EastTerm())], n_robots=3)(x, 2)
    expected = torch.zeros_like(x)
    expected[..., 0] = 2.0 * 15.0  # weight x dJ/dp x dp/dx_norm
    torch.testing.assert_close(east, expected)
    gather = Guide(model, NOISY, [(0.5, GatherTerm())], n_robots=3)(x, 2)
    both = Guide(model, NOISY, [(2.0, EastTerm()), (0.5, GatherTerm())], n_robots=3)(x, 2)
    torch.testing.assert_close(both, east + gather)


def test_zero_weights_drop_their_terms_and_outside_the_window_nothing_moves():
    model, x = _model(), torch.randn(3, HORIZON, 4)
    idle = Guide(model, NOISY, [(0.0, EastTerm())], n_robots=3)
    assert idle.terms == [] and torch.equal(idle(x, 2), torch.zeros_like(x))
    late = Guide(
        model,
        GuidanceConfig(window=0.25, space="noisy", ascent_steps=1),
        [(1.0, EastTerm())],
        n_robots=3,
    )
    assert torch.equal(late(x, 2), torch.zeros_like(x))  # 0.25 x 8 steps: t < 2 only
    assert not torch.equal(late(x, 1), torch.zeros_like(x))


def test_a_configs_guide_holds_the_terms_of_its_positive_weights_in_summing_order():
    model = _model()
    maze = Maze("open", (-15.0, -15.0, 15.0, 15.0), np.zeros((0, 4)))
    config = GuidanceConfig(scale=0.0, clearance_scale=0.1, separation_scale=0.2)
    guide = JointGuide(model, config, n_robots=2, maze=maze)
    names = [type(term).__name__ for _, term in guide.terms]
    assert names == ["SeparationTerm", "ClearanceTerm"]
    assert [weight for weight, _ in guide.terms] == [0.2, 0.1]
