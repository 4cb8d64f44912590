"""The lambda sweep: selection criterion by hand, then partitions run in parallel processes."""

import os
import subprocess
import sys

import dagster as dg
import pandas as pd
import pytest
import yaml
from tiny_profile import materialize_tiny

from mrdiff.evaluation.plans import choose_guidance_scale, sweep_summary
from pipeline import home
from pipeline.assets.sweep import PartitionEntry, check_one_sweep
from pipeline.storage import StoreError, load_latest
from pipeline.sweeps import defs as sweep_defs

pytestmark = pytest.mark.slow

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rows(scale, r_agent, r_obs):
    return pd.DataFrame({"guidance_scale": scale, "r_agent": r_agent, "r_obs": r_obs})


def test_sweep_summary_and_the_criterion_by_hand():
    metrics = pd.concat(
        [
            rows(0.0, [4.0, 6.0], [2.0, 2.0]),  # baseline: R_agent 5, R_obs 2
            rows(10.0, [2.0, 4.0], [3.0, 5.0]),  # -2 points, R_obs +2
            rows(100.0, [0.0, 0.0], [6.0, 6.0]),  # -5 points, R_obs +4: too many walls
        ]
    )
    summary = sweep_summary(metrics)
    assert list(summary.guidance_scale) == [0.0, 10.0, 100.0]
    assert list(summary.r_agent_delta) == [0.0, -2.0, -5.0]
    assert list(summary.r_obs_delta) == [0.0, 2.0, 4.0]
    assert summary.r_agent_std.iloc[0] == pytest.approx(2**0.5)
    assert choose_guidance_scale(summary, max_obs_rise=3.0) == 10.0
    assert choose_guidance_scale(summary, max_obs_rise=4.0) == 100.0
    assert choose_guidance_scale(summary, max_obs_rise=1.0) == 0.0
    with pytest.raises(ValueError, match="lambda = 0 rows"):
        sweep_summary(metrics[metrics.guidance_scale > 0])


def test_the_criterion_over_two_validation_scenarios_needs_every_one():
    ring = pd.concat(
        [rows(0.0, [10.0], [1.0]), rows(0.01, [4.0], [2.0]), rows(0.02, [0.0], [2.5])]
    ).assign(scenario="ring")
    convoy = pd.concat(
        [rows(0.0, [60.0], [0.0]), rows(0.01, [20.0], [1.0]), rows(0.02, [5.0], [3.5])]
    ).assign(scenario="convoy")
    summary = sweep_summary(pd.concat([ring, convoy]))
    convoy_rows = summary[summary.scenario == "convoy"].set_index("guidance_scale")
    assert convoy_rows.r_agent_delta.to_dict() == {0.0: 0.0, 0.01: -40.0, 0.02: -55.0}
    # 0.02 drops most on both, but raises convoy's R_obs 3.5 points: 0.01 is chosen.
    assert choose_guidance_scale(summary, max_obs_rise=3.0) == 0.01
    assert choose_guidance_scale(summary, max_obs_rise=4.0) == 0.02
    # Equal mean drops: the smaller lambda.
    tie = summary.assign(r_agent_delta=summary.r_agent_delta.where(summary.guidance_scale == 0, -1))
    assert choose_guidance_scale(tie, max_obs_rise=4.0) == 0.01
    with pytest.raises(ValueError, match=r"scenarios \['convoy'\] have none"):
        sweep_summary(pd.concat([ring, convoy[convoy.guidance_scale > 0]]))


def test_the_sweep_runs_partitions_in_parallel_and_aggregates_them(instance, tmp_path):
    materialize_tiny(
        instance, ["single_agent_policy", "trajectories", "diffusion_checkpoint", "mappo_critic"]
    )
    config = tmp_path / "sweep.yaml"
    config.write_text(yaml.safe_dump({"ops": {"lambda_sweep": {"config": {"repeats": 1}}}}))
    env = {**os.environ, "DAGSTER_HOME": str(home.dagster_home())}
    command = [sys.executable, "-m", "pipeline.sweeps", "--partitions", "0,10", "-c", str(config)]
    done = subprocess.run(command, env=env, cwd=REPO, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]

    runs = {
        r.dagster_run.tags.get("dagster/partition"): r
        for r in instance.get_run_records(dg.RunsFilter(job_name="__ASSET_JOB"))
    }
    first, second = runs["0"], runs["10"]
    assert first.dagster_run.run_id != second.dagster_run.run_id
    # Two workers: each partition's run started before the other one ended.
    assert first.start_time < second.end_time and second.start_time < first.end_time
    summary = load_latest(instance, "lambda_sweep_summary")
    # Every validation scenario, each with its own baseline.
    assert sorted(zip(summary.scenario, summary.guidance_scale, strict=True)) == [
        (name, scale) for name in ("convoy", "convoy16", "convoy8", "ring") for scale in (0.0, 10.0)
    ]
    assert (summary[summary.guidance_scale == 0].r_agent_delta == 0.0).all()
    event = instance.get_latest_materialization_event(dg.AssetKey("lambda_sweep_summary"))
    meta = event.asset_materialization.metadata
    assert meta["chosen_lambda"].value in (0.0, 10.0)
    assert "| ring | 0 " in meta["table_sweep"].value
    assert "| convoy | 10" in meta["table_sweep"].value

    # The partition's lambda is in its cache key: the two partitions hold different values.
    versions = {
        partition: record.asset_materialization.tags["dagster/data_version"]
        for partition in ("0", "10")
        for record in instance.fetch_materializations(
            dg.AssetRecordsFilter(
                asset_key=dg.AssetKey("lambda_sweep"), asset_partitions=[partition]
            ),
            limit=1,
        ).records
    }
    assert len(set(versions.values())) == 2


def test_the_sweep_location_refers_to_the_main_assets():
    graph = sweep_defs.resolve_asset_graph()
    sweep = graph.get(dg.AssetKey("lambda_sweep"))
    assert {k.to_user_string() for k in sweep.parent_keys} == {
        "diffusion_checkpoint",
        "mappo_critic",
    }
    assert not graph.get(dg.AssetKey("mappo_critic")).is_materializable


def test_a_sweep_mixing_settings_or_without_its_baseline_is_refused(tmp_path):
    ring = {"scenarios": ["ring", "convoy"], "repeats": 10, "seed": 1}

    def entry(settings):
        return PartitionEntry("v", tmp_path, settings)

    check_one_sweep({"0": entry(ring), "10": entry(dict(ring))})
    with pytest.raises(StoreError, match=r"partition '0' \(the baseline\) has never been"):
        check_one_sweep({"10": entry(ring)})
    mixed = {"0": entry(ring), "3": entry({**ring, "repeats": 2}), "10": entry(ring)}
    with pytest.raises(StoreError) as info:
        check_one_sweep(mixed)
    assert "partitions ['3'] were planned with other settings" in str(info.value)
    assert "--partitions 3 " in str(info.value)
