"""diffusion_checkpoint under real Dagster, MLflow and the store, on a tiny profile."""

import dagster as dg
import pytest
import torch
from tiny_profile import TINY_OPS

from mrdiff.diffusion.model import from_checkpoint
from mrdiff.evaluation.metrics import max_plan_step
from mrdiff.guidance.wall_safety import WallSafetyConfig
from pipeline.assets.diffusion import (
    DiffusionCheckConfig,
    WallSafetyFields,
    diffusion_checkpoint,
    diffusion_plan_quality,
    plan_quality_passed,
)
from pipeline.assets.single_agent import single_agent_policy, trajectories
from pipeline.edge import ConfigFieldError
from pipeline.storage import VersionedIOManager, load_latest
from pipeline.tracking import MlflowTracking

pytestmark = pytest.mark.slow

OPS = {k: TINY_OPS[k] for k in ("single_agent_policy", "trajectories")}
OPS |= {k: TINY_OPS[k] for k in ("diffusion_checkpoint", "diffusion_checkpoint_plan_quality")}


def materialise(instance):
    return dg.materialize(
        [single_agent_policy, trajectories, diffusion_checkpoint, diffusion_plan_quality],
        instance=instance,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={"ops": OPS},
    )


def meta(result, key):
    (materialization,) = result.asset_materializations_for_node("diffusion_checkpoint")
    return materialization.metadata[key].value


def test_diffusion_checkpoint_trains_is_checked_cached_and_loadable(instance):
    first = materialise(instance)
    assert meta(first, "cache_hit") is False
    assert meta(first, "goal_error_m") < 1e-4 and meta(first, "start_error_m") < 1e-4
    assert "data:image/png;base64," in meta(first, "figure_loss")
    assert "data:image/png;base64," in meta(first, "figure_samples")
    checks = {e.check_name: e.passed for e in first.get_asset_check_evaluations()}
    assert checks["plan_quality"] is True
    stored = load_latest(instance, "diffusion_checkpoint")
    model = from_checkpoint(stored, horizon=176, state_dim=2)  # a spline of positions
    assert model.length == 32
    plan = model.sample(torch.tensor([[-11.0, -11.0]]), torch.tensor([[-9.0, -11.0]]), seed=0)
    assert plan.shape == (1, 176, 2)
    second = materialise(instance)
    assert meta(second, "cache_hit") is True
    assert meta(second, "cache_key") == meta(first, "cache_key")


def test_plan_quality_check_fails_on_walls_dynamics_or_big_steps():
    good = {
        "start_error_m": 0.0,
        "goal_error_m": 0.0,
        "wall_contact_share": 0.01,
        "max_step_m": 0.3,
        "max_step_ratio": 1.5,
        "wall_safe_share": 0.99,
        "within_limits_share": 1.0,
    }

    def check(q, **kw):
        return plan_quality_passed(q, DiffusionCheckConfig(**kw))

    assert check(good)
    assert not check({**good, "wall_contact_share": 0.2})
    assert not check({**good, "max_step_m": max_plan_step() + 0.01})
    assert not check({**good, "goal_error_m": 0.3})
    assert not check({**good, "max_step_ratio": 3.5})  # a jump, e.g. next to an inpainted end
    assert not check({**good, "wall_safe_share": 0.97})  # a body through a wall
    assert check({**good, "wall_safe_share": 0.97}, min_wall_safe=0.95)
    assert not check({**good, "within_limits_share": 0.9})


def test_the_checks_wall_levers_are_the_library_defaults_and_none_means_off():
    assert WallSafetyFields().to_library() == WallSafetyConfig()
    fields = WallSafetyFields(clearance_cap=2.0, max_gradient=None, max_route_ratio=1.5)
    levers = fields.to_library()
    assert (levers.clearance_cap, levers.max_gradient, levers.max_route_ratio) == (2.0, None, 1.5)
    message = r"plan_quality.config.wall_safety.max_gradient = 0.0 is not accepted: .* greater"
    with pytest.raises(ConfigFieldError, match=message):
        DiffusionCheckConfig(wall_safety={"max_gradient": 0.0})
    message = r"plan_quality.config.wall_safety.attempts = 0 is not accepted: .* greater than"
    with pytest.raises(ConfigFieldError, match=message):
        DiffusionCheckConfig(wall_safety={"attempts": 0})
    assert max_plan_step() == pytest.approx(1.5 * 2.9975 * 0.14)
