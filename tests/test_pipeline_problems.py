"""The problem sets' location: a partition planned by both planners and judged, from a real
Dagster instance and MLflow store, with the main location's diffusion_checkpoint."""

import os
import subprocess
import sys

import dagster as dg
import pytest
import yaml
from tiny_profile import materialize_tiny

from mrdiff.maze import load_maze
from mrdiff.scenarios.problem_sets import problem_set
from pipeline import home
from pipeline.assets.problems import SETS
from pipeline.problem_sets import defs as problem_defs
from pipeline.storage import load_latest

pytestmark = pytest.mark.slow

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_partitions_are_the_sets_of_every_split():
    keys = set(problem_defs.resolve_asset_graph().get(dg.AssetKey("problem_plans")).partitions_def
               .get_partition_keys())  # fmt: skip
    assert {"validation.random4", "validation.swap32", "test.crossing16", "test.random64"} <= keys
    assert keys == set(SETS)


def test_a_set_is_planned_by_both_planners_and_judged(instance, tmp_path):
    materialize_tiny(instance, ["single_agent_policy", "trajectories", "diffusion_checkpoint"])
    config = tmp_path / "problems.yaml"
    plans = {"count": 2, "model": {"rounds": 1}, "time_limit": 30.0}
    config.write_text(yaml.safe_dump({"ops": {"problem_plans": {"config": plans}}}))
    env = {**os.environ, "DAGSTER_HOME": str(home.dagster_home())}
    command = [
        sys.executable,
        "-m",
        "pipeline.problem_sets",
        "--sets",
        "random4",
        "-c",
        str(config),
    ]
    done = subprocess.run(command, env=env, cwd=REPO, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    table = load_latest(instance, "problem_table", partition="validation.random4")
    assert sorted(set(zip(table.problem, table.planner, strict=True))) == [
        (f"random4-{k}", planner) for k in range(2) for planner in ("grid", "model")
    ]
    expected = problem_set(SETS["validation.random4"], load_maze("paper"))[:2]
    stored = load_latest(instance, "problem_plans", partition="validation.random4")
    first = stored[(stored.problem == "random4-0") & (stored.planner == "model") & (stored.t == 0)]
    assert (
        abs(first.sort_values("agent")[["x", "y"]].to_numpy() - expected[0].starts()).max() < 1e-3
    )
    # Every failure has its reason; the table is each plan's verdict.
    assert set(table.failure) <= {"", "pair", "wall", "dynamics", "goal", "time"}
    assert (table.success == (table.failure == "")).all()
    # Every plan that exists was driven by the cars; a missing one has no run.
    assert {"clean", "car_contact_share", "unsettled_cars"} <= set(table.columns)
    found = stored.groupby(["problem", "planner"]).x.apply(lambda x: x.notna().all())
    driven = table.set_index(["problem", "planner"]).clean.notna()
    assert (driven == found.reindex(driven.index)).all()
