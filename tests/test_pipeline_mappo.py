"""mappo_critic under real Dagster, MLflow and the versioned store."""

import dagster as dg
import numpy as np
import pytest
import torch
from mlflow import MlflowClient

from mrdiff.critics.joint import critic_from_state, trajectory_value
from pipeline import home
from pipeline.assets.coordination import (
    MappoCheckConfig,
    mappo_critic,
    mappo_formation_error,
)
from pipeline.storage import VersionedIOManager, load_latest
from pipeline.tracking import MlflowTracking

pytestmark = pytest.mark.slow

ASSETS = [mappo_critic, mappo_formation_error]
# A tiny profile (a few seconds): an untrained team, so the check's threshold is lifted.
# The set critic trains 7 team sizes, one copy each here: 51 rows a step, 3 updates.
TINY = {
    "ppo": {"total_steps": 51 * 32 * 3, "num_steps": 32, "hidden": 32},
    "env": {"max_steps": 40},
    "num_envs": 8,
    "eval_episodes": 4,
}
CHECK = {"max_formation_error": 100.0, "max_goal_distance": 100.0}


def run(instance, **overrides):
    return dg.materialize(
        ASSETS,
        instance=instance,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={
            "ops": {
                "mappo_critic": {"config": {**TINY, **overrides}},
                "mappo_critic_formation_error": {"config": CHECK},
            }
        },
    )


def meta(result, key):
    (materialization,) = result.asset_materializations_for_node("mappo_critic")
    return materialization.metadata[key].value


def test_materialise_track_cache_and_load_the_critic(instance):
    first = run(instance)
    assert first.success and meta(first, "cache_hit") is False
    checks = {e.check_name: e.passed for e in first.get_asset_check_evaluations()}
    assert checks == {"formation_error": True}
    for figure in ("formation_distance", "formation_episode", "value_gradient"):
        assert "data:image/png;base64," in meta(first, f"figure_{figure}")
    assert 0.0 <= meta(first, "overlap_preference") <= 1.0

    client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
    run_id = meta(first, "mlflow_run_id")
    params = client.get_run(run_id).data.params
    assert params["ppo.total_steps"] == str(TINY["ppo"]["total_steps"])
    assert params["env.target_distance"] == "[2.0, 35.0]"
    # The set critic (the default) logs each team size's formation error.
    history = client.get_metric_history(run_id, "formation_error_n4")
    assert 1 <= len(history) <= 3
    assert meta(first, "critic") == "set" and meta(first, "eval_formation_error_n16_m") > 0
    assert 0 <= meta(first, "eval_success_rate_n16") <= 1
    artifacts = {a.path for a in client.list_artifacts(run_id, "figures")}
    assert "figures/value_gradient.png" in artifacts

    # The stored value is the critic; V(X) runs on it without the actor or the env.
    stored = load_latest(instance, "mappo_critic")
    critic = critic_from_state(stored)
    positions = torch.randn(4, 8, 2, requires_grad=True)
    value = trajectory_value(
        critic, positions, torch.tensor([10.0, 10.0]), torch.tensor(stored["offsets"])
    )
    value.backward()
    assert torch.isfinite(positions.grad).all()

    # Same config again: a cache hit with the same key; a changed knob recomputes.
    second = run(instance)
    assert meta(second, "cache_hit") is True
    assert meta(second, "cache_key") == meta(first, "cache_key")
    assert meta(second, "eval_formation_error_m") == meta(first, "eval_formation_error_m")
    third = run(instance, ppo={**TINY["ppo"], "seed": 1})
    assert meta(third, "cache_hit") is False


@pytest.mark.parametrize(
    "critic, dims",
    [
        # The set critic: 3 nearest neighbours (6 + 5 x 3 + 2), 16 padded rows of 9 features.
        ("set", {"obs": 23, "critic": 144, "act": 2, "n_agents": None}),
        # The joint critic of 4 robots: block 12 + action 2 + one-hot id 4, joint state 48.
        ("joint", {"obs": 18, "critic": 48, "act": 2, "n_agents": 4}),
    ],
)
def test_stored_critic_loads_with_weights_only(instance, critic, dims):
    run(instance, critic=critic)
    (version_dir,) = [
        p for p in (home.store_root() / "mappo_critic").iterdir() if not p.name.startswith(".")
    ]
    stored = torch.load(version_dir / "value.pt", weights_only=True)
    assert stored["dims"] == dims
    assert np.shape(stored["offsets"]) == (4, 2)
    assert (
        type(critic_from_state(stored)).__name__ == {"set": "SetCritic", "joint": "Critic"}[critic]
    )


def test_check_fails_above_either_threshold():
    # In formation (0.42 m) but 2 m and 4 m from the robots' goals: a mean of 3.0 m.
    stored = {
        "evaluation": {"formation_error": 0.42, "goal_distance": [2.0, 4.0], "success_rate": 0.5}
    }

    def passed(**bounds):
        return mappo_formation_error(config=MappoCheckConfig(**bounds), mappo_critic=stored)

    assert not passed(max_formation_error=0.3, max_goal_distance=5.0).passed
    assert not passed(max_formation_error=0.5, max_goal_distance=2.9).passed
    result = passed(max_formation_error=0.5, max_goal_distance=3.0)
    assert result.passed
    assert result.metadata["eval_formation_error_m"].value == 0.42
    assert result.metadata["eval_goal_distance_m"].value == 3.0
