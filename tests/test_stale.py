"""Unsynced assets after a code_version bump, and `make rerun-stale` bringing them back."""

import os
import subprocess

import dagster as dg
import pytest
from contracts import ASSETS
from tiny_profile import TINY_PIPELINE_OPS, write_tiny_config

from pipeline import home
from pipeline.definitions import defs
from pipeline.stale import main, rerun_selection, sync_status
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

pytestmark = pytest.mark.slow

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def materialize(instance, assets, selection):
    # Dagster accepts config only for selected ops: the assets and their checks.
    ops = {
        op: config
        for op, config in TINY_PIPELINE_OPS.items()
        if any(op == name or op.startswith(f"{name}_") for name in selection)
    }
    checks = [*defs.resolve_asset_graph().asset_check_keys]
    result = dg.materialize(
        [*assets, *defs.asset_checks],
        instance=instance,
        selection=dg.AssetSelection.assets(*selection)
        | dg.AssetSelection.checks(*[c for c in checks if c.asset_key.path[0] in selection]),
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={"ops": ops},
    )
    assert result.success
    return result


def test_a_code_version_bump_marks_it_and_downstream_unsynced_and_rerun_stale_syncs(
    instance, tmp_path, capsys
):
    materialize(instance, defs.assets, ASSETS)
    assert {state for state, _ in sync_status(instance, defs).values()} == {"FRESH"}

    # Materialise mappo_critic from code whose version differs from the checked-out one:
    # against the real definitions it is now unsynced, and so is everything it feeds.
    bumped = [
        dg.map_asset_specs(lambda s: s.replace_attributes(code_version="99"), [a])[0]
        if a.key.path == ["mappo_critic"]
        else a
        for a in defs.assets
    ]
    materialize(instance, bumped, ["mappo_critic"])
    status = sync_status(instance, defs)
    stale = [name for name, (state, _) in status.items() if state == "STALE"]
    assert stale == ["mappo_critic", "guided_plans"]
    assert any("code version" in reason for reason in status["mappo_critic"][1])
    assert rerun_selection(defs, stale) == [
        "mappo_critic",
        "guided_plans",
        "executed_plans",
        "metric_table",
        "execution_table",
    ]

    main([])  # `python -m pipeline.stale`, on the instance at $DAGSTER_HOME
    report = capsys.readouterr().out
    assert "mappo_critic: stale\n  mappo_critic: has a new code version" in report
    assert (
        "rerun: mappo_critic, guided_plans, executed_plans, metric_table, execution_table" in report
    )

    env = {**os.environ, "DAGSTER_HOME": str(home.dagster_home())}
    before = {r.run_id for r in instance.get_runs()}
    profile = write_tiny_config(tmp_path / "tiny.yaml")
    make = subprocess.run(
        ["make", "rerun-stale", f"PROFILE={profile}"],
        env=env,
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert make.returncode == 0, make.stdout[-3000:] + make.stderr[-3000:]
    (new_run,) = [r for r in instance.get_runs() if r.run_id not in before]
    materialized = {
        e.asset_key.to_user_string()
        for e in instance.get_records_for_run(
            new_run.run_id, of_type=dg.DagsterEventType.ASSET_MATERIALIZATION
        ).records
        for e in [e.event_log_entry.dagster_event]
    }
    assert materialized == {
        "mappo_critic",
        "guided_plans",
        "executed_plans",
        "metric_table",
        "execution_table",
    }
    assert {state for state, _ in sync_status(instance, defs).values()} == {"FRESH"}
    main(["--selection"])
    assert capsys.readouterr().out.strip() == ""
