"""The seed study: its arithmetic over seeds, and two seeds through a real dask cluster."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
import pytest
import yaml
from mlflow import MlflowClient
from scipy import stats
from tiny_profile import TINY_PIPELINE_OPS

from mrdiff.evaluation.plans import evaluate_plans
from mrdiff.evaluation.seeds import over_seeds, seed_rows
from pipeline import home
from pipeline.assets.seed_study import SEED_ASSETS, SeedEntry, check_one_profile
from pipeline.lineage import PID_TAG
from pipeline.seed_cluster import SCHEDULER_ENV, SeedCluster
from pipeline.seed_runs import study_run_config
from pipeline.storage import StoreError, load_latest

pytestmark = pytest.mark.slow

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEEDED = [a.key.to_user_string() for a in SEED_ASSETS]
SUMMARY = dg.AssetKey(["seed_study", "summary"])


def test_over_seeds_is_the_mean_and_its_t_interval():
    rows = pd.DataFrame(
        {
            "seed": [0, 1, 2, 0, 1, 2],
            "scenario": "paper",
            "method": ["baseline"] * 3 + ["guided"] * 3,
            "r_agent": [50.0, 60.0, 70.0, 30.0, 40.0, 20.0],
            "r_obs": [4.0, 5.0, 6.0, 7.0, 7.0, 7.0],
            "r_agent_delta": [0.0, 0.0, 0.0, -20.0, -20.0, -50.0],
            "r_obs_delta": [0.0, 0.0, 0.0, 3.0, 2.0, 1.0],
            "success_pct": [0.0, 50.0, 100.0, 100.0, 100.0, 100.0],
            "plans": 2,
        }
    )
    summary = over_seeds(rows).set_index("method")
    guided = summary.loc["guided"]
    assert guided.seeds == 3
    assert guided.r_agent_mean == pytest.approx(30.0)
    assert guided.r_agent_std == pytest.approx(10.0)
    half = stats.t.ppf(0.975, 2) * 10.0 / np.sqrt(3)  # 24.8 points
    assert guided.r_agent_ci_low == pytest.approx(30.0 - half)
    assert guided.r_agent_ci_high == pytest.approx(30.0 + half)
    assert guided.r_agent_delta_mean == pytest.approx(-30.0)
    assert guided.r_obs_std == 0.0 and guided.success_pct_std == 0.0
    assert summary.loc["baseline"].success_pct_mean == pytest.approx(50.0)
    one = over_seeds(rows[rows.seed == 0]).set_index("method").loc["guided"]
    assert (one.r_agent_std, one.r_agent_ci_low, one.r_agent_ci_high) == (0.0, 30.0, 30.0)
    # Pooled: the baseline's plans are 0 + 1 + 2 collision-free of 3 x 2; Wilson by hand,
    # z = 1.96: centre (0.5 + z^2/12) / (1 + z^2/6), half z / (1 + z^2/6) sqrt(1/24 + z^2/144).
    baseline = summary.loc["baseline"]
    assert (baseline.free_plans, baseline.plans) == (3, 6)
    z = 1.959964
    centre, half = (
        (0.5 + z * z / 12) / (1 + z * z / 6),
        z / (1 + z * z / 6) * np.sqrt(1 / 24 + z * z / 144),
    )
    assert baseline.free_ci_low == pytest.approx(100 * (centre - half), abs=1e-4)  # 18.8 %
    assert baseline.free_ci_high == pytest.approx(100 * (centre + half), abs=1e-4)  # 81.2 %
    assert (guided.free_plans, guided.free_ci_high) == (6, 100.0)


def test_the_study_takes_the_profiles_settings_of_the_retrained_stages():
    profile = {
        "ops": {
            "diffusion_checkpoint": {"config": {"epochs": 2}},
            "mappo_critic": {"config": {"total_steps": 10}},
            "guided_plans": {"config": {"repeats": 2}},
            "executed_plans": {"config": {"gif_stride": 4}},
        }
    }
    assert study_run_config(profile) == {
        "ops": {
            "seed_study__diffusion_checkpoint": {"config": {"epochs": 2}},
            "seed_study__mappo_critic": {"config": {"total_steps": 10}},
            "seed_study__guided_plans": {"config": {"repeats": 2}},
        }
    }


def test_plans_sets_every_methods_joint_plans_and_caps_the_paired_repeats():
    profile = {"ops": {"guided_plans": {"config": {"repeats": 10, "success_repeats": 50}}}}
    planning = study_run_config(profile, plans=4)["ops"]["seed_study__guided_plans"]["config"]
    assert (planning["repeats"], planning["success_repeats"]) == (4, 4)
    planning = study_run_config(profile, plans=20)["ops"]["seed_study__guided_plans"]["config"]
    assert (planning["repeats"], planning["success_repeats"]) == (10, 20)
    assert profile["ops"]["guided_plans"]["config"]["success_repeats"] == 50  # not mutated
    # A profile that leaves repeats to the default (10) keeps it when plans is larger.
    bare = study_run_config({"ops": {}}, plans=20)["ops"]["seed_study__guided_plans"]["config"]
    assert (bare["repeats"], bare["success_repeats"]) == (10, 20)


def test_plans_below_one_is_refused_with_the_value():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pipeline.seed_runs",
            "--seeds",
            "0",
            "-c",
            "x.yaml",
            "--plans",
            "0",
        ],
        capture_output=True,
        text=True,
    )
    assert (
        out.returncode == 2
        and "--plans takes an integer >= 1" in out.stderr
        and "got 0" in out.stderr
    )


def test_the_executor_names_the_missing_scheduler(monkeypatch):
    from types import SimpleNamespace

    from pipeline.seed_cluster import RunScopedDaskExecutor, seed_study_executor

    create = seed_study_executor.executor_creation_fn
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    with pytest.raises(dg.DagsterInvalidConfigError, match=SCHEDULER_ENV):
        create(SimpleNamespace(executor_config={}))
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://127.0.0.1:8786")
    executor = create(SimpleNamespace(executor_config={}))
    assert isinstance(executor, RunScopedDaskExecutor)
    assert executor.cluster_type == "existing"
    assert executor.cluster_configuration == {"address": "tcp://127.0.0.1:8786"}


def _entry(tmp_path, name, config, upstream=None):
    directory = tmp_path / name.replace("/", "_")
    directory.mkdir()
    versions = {up: {"path": str(path)} for up, path in (upstream or {}).items()}
    record = {"config": config, "upstream_versions": versions}
    (directory / "record.json").write_text(json.dumps(record))
    return directory


def _seed_chain(tmp_path, seed, repeats):
    prefix = tmp_path / f"seed{seed}"
    prefix.mkdir()
    checkpoint = _entry(prefix, "seed_study/diffusion_checkpoint", {"epochs": 2, "seed": seed})
    critic = _entry(prefix, "seed_study/mappo_critic", {"ppo": {"seed": seed, "hidden": 64}})
    plans = _entry(
        prefix,
        "seed_study/guided_plans",
        {"repeats": repeats, "seed": 1},
        {"seed_study/diffusion_checkpoint": checkpoint, "seed_study/mappo_critic": critic},
    )
    table = _entry(prefix, "seed_study/metric_table", {}, {"seed_study/guided_plans": plans})
    return SeedEntry("v", table)


def test_a_study_mixing_profiles_is_refused(tmp_path):
    # The training seeds differ by design; the rest must not.
    check_one_profile({0: _seed_chain(tmp_path, 0, 2), 1: _seed_chain(tmp_path, 1, 2)})
    mixed = {0: _seed_chain(tmp_path, 10, 2), 3: _seed_chain(tmp_path, 3, 5)}
    with pytest.raises(StoreError) as info:
        check_one_profile(mixed)
    assert "partitions [3] were made with other settings" in str(info.value)
    assert "seed_study/guided_plans" in str(info.value) and "--seeds 3 " in str(info.value)


def tiny_study_profile(path):
    """The tiny profile, its plans on the paper scenario only (the study's cost is its
    training; three scenarios would triple the planning)."""
    ops = {k: v for k, v in TINY_PIPELINE_OPS.items() if not k.startswith("executed")}
    ops["guided_plans"] = {"config": {**ops["guided_plans"]["config"], "scenarios": ["paper"]}}
    path.write_text(yaml.safe_dump({"ops": ops}, sort_keys=False))
    return path


def run_study(env, profile, *extra):
    command = [sys.executable, "-m", "pipeline.seed_runs", "--seeds", "0,1", "-c", str(profile)]
    done = subprocess.run(
        [*command, *extra], env=env, cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]


def latest_of(instance, key, partition=None):
    """The latest materialisation record of an asset (in one partition)."""
    records = instance.fetch_materializations(
        dg.AssetRecordsFilter(
            asset_key=dg.AssetKey.from_user_string(key),
            asset_partitions=[partition] if partition is not None else None,
        ),
        limit=1,
    ).records
    return records[0]


def partition_materialisations(instance):
    """(asset, seed) -> (data version, run id, cache hit, stored path)."""
    out = {}
    for key in SEEDED:
        for seed in ("0", "1"):
            record = latest_of(instance, key, seed)
            mat = record.asset_materialization
            out[(key, seed)] = (
                mat.tags["dagster/data_version"],
                record.run_id,
                mat.metadata["cache_hit"].value,
                mat.metadata["path"].value,
            )
    return out


def test_two_seeds_run_on_two_dask_workers_and_a_rerun_is_a_cache_hit(instance, tmp_path):
    profile = tiny_study_profile(tmp_path / "tiny.yaml")
    with SeedCluster(workers=2) as cluster:
        worker_pids = set(cluster.worker_pids().values())
        env = {**os.environ, SCHEDULER_ENV: cluster.address}
        start = time.monotonic()
        run_study(env, profile)
        first_seconds = time.monotonic() - start
        first = partition_materialisations(instance)

        # The instance: one run per seed, both at once, every seed asset in each.
        runs = {seed: {first[(key, seed)][1] for key in SEEDED} for seed in ("0", "1")}
        assert all(len(ids) == 1 for ids in runs.values()) and runs["0"] != runs["1"]
        records = {
            seed: instance.get_run_record_by_id(next(iter(ids))) for seed, ids in runs.items()
        }
        assert records["0"].start_time < records["1"].end_time
        assert records["1"].start_time < records["0"].end_time
        assert not any(hit for _, _, hit, _ in first.values())
        # The seed is in every cache key: the two seeds' values differ, stage by stage.
        for key in SEEDED:
            assert first[(key, "0")][0] != first[(key, "1")][0]
        # The store: each value under seed_study/<stage>/<its version>.
        store = home.store_root()
        for (key, _), (version, _, _, path) in first.items():
            assert path == str(store.joinpath(*key.split("/"), version))
            assert (store.joinpath(*key.split("/"), version) / "record.json").is_file()
        # Each seed's plans were made from that seed's models, its metrics from its plans.
        for seed in ("0", "1"):
            for stage, inputs in (
                ("seed_study/guided_plans", SEEDED[:2]),
                ("seed_study/metric_table", SEEDED[2:3]),
            ):
                record = json.loads((Path(first[(stage, seed)][3]) / "record.json").read_text())
                for upstream in inputs:
                    used = record["upstream_versions"][upstream]["data_version"]
                    assert used == first[(upstream, seed)][0], (stage, seed, upstream)
        # The seeds trained different models.
        checkpoints = [
            load_latest(instance, "seed_study/diffusion_checkpoint", seed) for seed in ("0", "1")
        ]
        assert checkpoints[0]["config"]["seed"] == 0 and checkpoints[1]["config"]["seed"] == 1

        # MLflow: one run per seed asset and seed, opened in a dask worker, both workers used.
        client = MlflowClient()
        experiment = client.get_experiment_by_name("mrdiff")
        tracked = client.search_runs(
            [experiment.experiment_id], "tags.`mrdiff.cache_hit` = 'false'", max_results=200
        )
        seeded_runs = [r for r in tracked if r.info.run_name in SEEDED]
        assert sorted(r.info.run_name for r in seeded_runs) == sorted(SEEDED * 2)
        assert {r.data.tags["dagster.run_id"] for r in seeded_runs} == runs["0"] | runs["1"]
        pids = {int(r.data.tags[PID_TAG]) for r in seeded_runs}
        assert pids == worker_pids

        # The summary: both seeds, each method's mean over them equals the seeds' own means.
        summary = load_latest(instance, SUMMARY)
        meta = latest_of(instance, "seed_study/summary").asset_materialization.metadata
        assert meta["seeds"].value == [0, 1]
        assert (summary.seeds == 2).all()
        per_seed = pd.concat(
            [
                seed_rows(seed, evaluate_plans(load_latest(instance, "seed_study/guided_plans", s)))
                for seed, s in ((0, "0"), (1, "1"))
            ]
        )
        for row in summary.itertuples():
            mine = per_seed[per_seed.method == row.method]
            assert row.r_agent_mean == pytest.approx(mine.r_agent.mean())
            assert row.r_obs_std == pytest.approx(mine.r_obs.std(ddof=1))
            assert row.success_pct_mean == pytest.approx(mine.success_pct.mean())
        assert "| 1 | paper | guided |" in meta["table_seed_study"].value

        # A rerun: every step a cache hit, the same versions, the same summary.
        start = time.monotonic()
        run_study(env, profile, "--no-upstream")
        rerun_seconds = time.monotonic() - start
        second = partition_materialisations(instance)
    for key, (version, run_id, hit, path) in second.items():
        assert hit, f"{key} was computed again"
        assert (version, path) == (first[key][0], first[key][3]) and run_id != first[key][1]
    summary_mat = latest_of(instance, "seed_study/summary").asset_materialization
    assert summary_mat.metadata["cache_hit"].value
    pd.testing.assert_frame_equal(load_latest(instance, SUMMARY), summary)
    hits = client.search_runs(
        [experiment.experiment_id], "tags.`mrdiff.cache_hit` = 'true'", max_results=200
    )
    assert sorted(r.info.run_name for r in hits if r.info.run_name in SEEDED) == sorted(SEEDED * 2)
    print(f"seed study of 2 tiny seeds: {first_seconds:.0f} s, rerun {rerun_seconds:.0f} s")
