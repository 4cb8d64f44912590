"""single_agent_policy and trajectories under real Dagster, MLflow and the versioned store."""

import time
from dataclasses import asdict

import dagster as dg
import numpy as np
import pytest
import torch
from contracts import LINEAGE
from mlflow import MlflowClient

from mrdiff.rl.maze_policy import MazePolicyConfig
from mrdiff.rl.trajectories import to_table
from pipeline import home
from pipeline.assets.single_agent import (
    PolicyCheckConfig,
    policy_held_out_success,
    single_agent_policy,
    trajectories,
    trajectories_valid,
)
from pipeline.definitions import defs
from pipeline.storage import VersionedIOManager, load_latest
from pipeline.tracking import MlflowTracking

pytestmark = pytest.mark.slow

ASSETS = [single_agent_policy, trajectories, policy_held_out_success, trajectories_valid]
# A quick profile: a weak policy is enough to exercise every path.
POLICY = {"ppo": {"total_steps": 40_960}, "num_envs": 32, "eval_pairs": 16}
CHECK = {"min_success": 0.0}
TRAJ = {"n_trajectories": 12, "batch": 24, "corner_share": 0.0, "max_failure_share": 0.97}


def run(instance, select=("single_agent_policy", "trajectories"), policy=None, traj=None):
    ops = {
        "single_agent_policy": {"config": {**POLICY, **(policy or {})}},
        "single_agent_policy_held_out_success": {"config": CHECK},
        "trajectories": {"config": {**TRAJ, **(traj or {})}},
    }
    start = time.perf_counter()
    result = dg.materialize(
        ASSETS,
        instance=instance,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={"ops": {k: v for k, v in ops.items() if k.split("_held")[0] in select}},
        selection=list(select),
    )
    return result, time.perf_counter() - start


def meta(result, name, key):
    (materialization,) = result.asset_materializations_for_node(name)
    return materialization.metadata[key].value


def test_code_location_links_the_stages_by_lineage():
    graph = defs.resolve_asset_graph()
    keys = {k.to_user_string() for k in graph.get_all_asset_keys()}
    parent = {k: {p.to_user_string() for p in graph.get(dg.AssetKey(k)).parent_keys} for k in keys}
    assert parent == LINEAGE  # docs/architecture.md, "Asset keys and lineage"
    checks = {c.name for c in graph.asset_check_keys}
    assert checks == {
        "held_out_success",
        "valid_trajectories",
        "plan_quality",
        "formation_error",
        "guidance_reduces_interference",
        "strict_success",
        "tracking_error",
        "goal_reach",
        "clean_runs",
    }


def test_materialise_cache_hit_partial_rerun_and_stored_values(instance):
    first, _ = run(instance)
    assert first.success
    policy = load_latest(instance, "single_agent_policy")
    assert set(policy) >= {"state_dict", "config", "held_out_success", "curve"}
    table = load_latest(instance, "trajectories")
    assert table.traj_id.nunique() == 12 and len(table) == 12 * 176
    assert 0.0 <= meta(first, "trajectories", "failure_share") < 0.97
    assert "data:image/png;base64," in meta(first, "trajectories", "figure_coverage")
    checks = {e.check_name: e.passed for e in first.get_asset_check_evaluations()}
    assert checks == {"held_out_success": True, "valid_trajectories": True}

    # Same command again: both are cache hits and return the same data versions.
    second, _ = run(instance)
    for name in ("single_agent_policy", "trajectories"):
        assert meta(second, name, "cache_hit") is True
        assert meta(second, name, "cache_key") == meta(first, name, "cache_key")

    # A trajectories knob recomputes trajectories only.
    third, _ = run(instance, traj={"seed": 5})
    assert meta(third, "single_agent_policy", "cache_hit") is True
    assert meta(third, "trajectories", "cache_hit") is False

    # trajectories alone loads the stored policy and names its MLflow run.
    alone, _ = run(instance, select=("trajectories",), traj={"seed": 6})
    assert meta(alone, "trajectories", "cache_hit") is False
    client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
    tags = client.get_run(meta(alone, "trajectories", "mlflow_run_id")).data.tags
    assert tags["mrdiff.upstream.single_agent_policy"] == meta(
        first, "single_agent_policy", "mlflow_run_id"
    )
    params = client.get_run(meta(first, "single_agent_policy", "mlflow_run_id")).data.params
    assert params["ppo.total_steps"] == "40960" and params["env.maze"] == "paper"
    curve = client.get_metric_history(
        meta(first, "single_agent_policy", "mlflow_run_id"), "rolling_success"
    )
    assert len(curve) == len(policy["curve"]["step"])


def test_policy_check_fails_below_its_threshold():
    stored = {"held_out_success": 0.42}
    low = policy_held_out_success(
        config=PolicyCheckConfig(min_success=0.9), single_agent_policy=stored
    )
    high = policy_held_out_success(
        config=PolicyCheckConfig(min_success=0.4), single_agent_policy=stored
    )
    assert (low.passed, high.passed) == (False, True)
    assert low.metadata["held_out_success"].value == 0.42


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        ("wall", "inside a wall"),
        ("nan", "hold NaN"),
        ("short", "do not have"),
    ],
)
def test_trajectory_check_fails_on_broken_data(breakage, message):
    states = np.zeros((2, 176, 5))
    states[:, :, 0] = np.linspace(-11, -9, 176)
    states[:, :, 1] = -11.0
    pairs = np.tile([-11.0, -11.0, -9.0, -11.0], (2, 1))
    table = to_table(states, pairs)
    if breakage == "wall":
        table.loc[5, "x"] = 0.0
    elif breakage == "nan":
        table.loc[7, "y"] = np.nan
    else:
        table = table.drop(index=table.index[-3:])
    policy = {"config": asdict(MazePolicyConfig())}
    result = trajectories_valid(table, policy)
    assert not result.passed
    assert message in result.metadata["problems"].value
    fine = trajectories_valid(
        to_table(states, np.tile([-11.0, -11.0, -9.0, -11.0], (2, 1))), policy
    )
    assert fine.passed


def test_stored_policy_loads_with_weights_only(instance):
    run(instance, select=("single_agent_policy",))
    path = home.store_root() / "single_agent_policy"
    (version_dir,) = [p for p in path.iterdir() if not p.name.startswith(".")]
    stored = torch.load(version_dir / "value.pt", weights_only=True)
    assert stored["dims"]["obs"] == 25


def test_an_edited_maze_file_retrains_and_a_shipped_name_keeps_its_key(instance, tmp_path):
    from pathlib import Path

    import mrdiff
    from mrdiff.maze import load_maze
    from pipeline.edge import maze_file_digest

    # A shipped maze changes only with the code: no digest, the keys stay as they were.
    assert maze_file_digest("maze", "paper", load_maze("paper")) == {}
    maze = tmp_path / "mine.yaml"
    text = (Path(mrdiff.__file__).parent / "mazes" / "paper.yaml").read_text()
    maze.write_text(text)
    tiny = {
        "env": {"maze": str(maze)},
        "ppo": {"total_steps": 256, "num_steps": 16},
        "num_envs": 8,
        "eval_pairs": 2,
    }
    select = ("single_agent_policy",)
    first, _ = run(instance, select, policy=tiny)
    assert meta(first, "single_agent_policy", "cache_hit") is False
    again, _ = run(instance, select, policy=tiny)
    assert meta(again, "single_agent_policy", "cache_hit") is True
    # Same path, other geometry: the core block shrinks by 0.5 m, so the policy is retrained.
    maze.write_text(text.replace("[-3.5, -3.5, 3.5, 3.5]", "[-3.0, -3.5, 3.5, 3.5]"))
    edited, _ = run(instance, select, policy=tiny)
    assert meta(edited, "single_agent_policy", "cache_hit") is False
    key = meta(edited, "single_agent_policy", "cache_key")
    assert key != meta(first, "single_agent_policy", "cache_key")
