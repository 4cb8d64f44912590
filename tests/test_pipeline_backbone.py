"""The pipeline backbone under real Dagster and a real MLflow sqlite store.

Two tiny assets stand in for pipeline stages: ``numbers`` (a DataFrame from a seed and a
size) and ``total`` (a dict computed from ``numbers``). ``CALLS`` counts how often each
``compute`` really ran, which is what tells a cache hit from a recomputation.
"""

import dataclasses
import json
import os
import socket
import subprocess
import time
from collections import Counter

import dagster as dg
import numpy as np
import pandas as pd
import pytest
import torch
from matplotlib.figure import Figure
from mlflow import MlflowClient

from pipeline import home, lineage
from pipeline.stage import StageResult, cache_key, materialize
from pipeline.storage import (
    StoreError,
    VersionedIOManager,
    load_latest,
    load_upstream,
    read_entry,
    write_entry,
)
from pipeline.tracking import MlflowTracking, TrackingUnavailable, flatten_params

CALLS: Counter[str] = Counter()
CRASH = {"numbers": False}
TAGS = (
    "dagster.run_id",
    "dagster.asset_key",
    "dagster.code_version",
    "mrdiff.cache_key",
    "mrdiff.cache_hit",
)


@dataclasses.dataclass
class Shape:
    mults: tuple[int, ...] = (1, 4, 8)


class NumbersConfig(dg.Config):
    seed: int = 0
    size: int = 8


class TotalConfig(dg.Config):
    scale: float = 1.0


def numbers_frame(seed: int, size: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame(
        {
            "traj_id": np.arange(size, dtype=np.int32),
            "t": np.arange(size, dtype=np.int16),
            "x": rng.normal(size=size).astype(np.float32),
            "method": [f"m{i % 2}" for i in range(size)],
        }
    )


def build_assets(numbers_code: str = "1", total_code: str = "1") -> list[dg.AssetsDefinition]:
    @dg.asset(code_version=numbers_code)
    def numbers(
        context: dg.AssetExecutionContext, config: NumbersConfig, tracking: MlflowTracking
    ) -> dg.Output:
        def compute(log):
            CALLS["numbers"] += 1
            if CRASH["numbers"]:
                raise RuntimeError("crash inside compute")
            df = numbers_frame(config.seed, config.size)
            for step in range(3):
                log(step, {"loss": 1.0 / (step + 1), "diverged": float("nan")})
            fig = Figure(figsize=(2, 2), dpi=50)
            fig.add_subplot().plot(df["x"])
            return StageResult(
                df,
                metadata={"rows": len(df), "mean_x": np.float32(df["x"].mean())},
                figures={"values": fig},
                tables={"head": "| traj_id | x |\n|---|---|\n" + f"| 0 | {df.x[0]:.3f} |"},
            )

        return materialize(context, tracking, config=config, compute=compute)

    @dg.asset(code_version=total_code)
    def total(
        context: dg.AssetExecutionContext,
        config: TotalConfig,
        tracking: MlflowTracking,
        numbers: pd.DataFrame,
    ) -> dg.Output:
        def compute(log):
            CALLS["total"] += 1
            return StageResult({"total": float(numbers["x"].sum()) * config.scale})

        return materialize(context, tracking, config=config, compute=compute)

    @dg.asset(code_version="1", deps=[numbers])
    def row_count(context: dg.AssetExecutionContext, tracking: MlflowTracking) -> dg.Output:
        def compute(log):
            CALLS["row_count"] += 1
            table = load_upstream(context, "numbers")  # read only on a cache miss
            return StageResult({"rows": len(table), "tensor": torch.arange(len(table))})

        return materialize(context, tracking, config={}, compute=compute)

    return [numbers, total, row_count]


@pytest.fixture(autouse=True)
def _reset_counters():
    CALLS.clear()
    CRASH["numbers"] = False


def run(instance, select=("numbers", "total"), *, code=("1", "1"), raise_on_error=True, **cfg):
    """Materialise the selected test assets; ``cfg`` holds per-asset config dicts."""
    configs = {"numbers": NumbersConfig, "total": TotalConfig}
    run_config = dg.RunConfig(
        {name: configs[name](**cfg.get(name, {})) for name in select if name in configs}
    )
    return dg.materialize(
        build_assets(*code),
        instance=instance,
        resources={"io_manager": VersionedIOManager(), "tracking": MlflowTracking()},
        run_config=run_config,
        selection=list(select),
        raise_on_error=raise_on_error,
    )


def mat(result, name):
    (materialization,) = result.asset_materializations_for_node(name)
    return materialization


def meta(result, name, key):
    return mat(result, name).metadata[key].value


def version(result, name):
    return mat(result, name).tags["dagster/data_version"]


def git_head() -> str:
    out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=home.REPO_ROOT, capture_output=True)
    return out.stdout.decode().strip()


def mlflow_client() -> MlflowClient:
    return MlflowClient(tracking_uri=home.mlflow_tracking_uri())


def test_cache_key_changes_only_with_its_inputs():
    base = cache_key("numbers", "1", {"seed": 0, "size": 8}, {"up": "v1"})
    assert base == cache_key("numbers", "1", {"size": 8, "seed": 0}, {"up": "v1"})
    assert base == cache_key("numbers", "1", NumbersConfig(seed=0, size=8), {"up": "v1"})
    # A library dataclass with a tuple keys like the plain dict of the same values.
    assert cache_key("a", "1", Shape(), {}) == cache_key("a", "1", {"mults": [1, 4, 8]}, {})
    changed = [
        cache_key("numbers", "1", {"seed": 1, "size": 8}, {"up": "v1"}),
        cache_key("numbers", "2", {"seed": 0, "size": 8}, {"up": "v1"}),
        cache_key("numbers", "1", {"seed": 0, "size": 8}, {"up": "v2"}),
        cache_key("total", "1", {"seed": 0, "size": 8}, {"up": "v1"}),
    ]
    assert len({base, *changed}) == 5
    assert len(base) == 64


def test_params_are_flattened_and_truncated():
    params = flatten_params({"model": {"dim": 32, "mults": (1, 4, 8)}, "notes": "x" * 7000})
    assert params["model.dim"] == "32"
    assert params["model.mults"] == "[1, 4, 8]"
    assert len(params["notes"]) == 6000 and params["notes"].endswith("[truncated]")


def test_store_round_trips_dataframe_and_tensor_dict(tmp_path):
    store = VersionedIOManager(base_dir=str(tmp_path / "store"))
    df = numbers_frame(3, 5)
    state = {"weight": torch.randn(3, 2), "meta": {"epochs": 40, "mults": [1, 2]}}
    for asset, value in (("frame", df), ("ckpt", state), ("summary", {"a": [1.5, None]})):
        with store.staging(asset, "v1") as tmp:
            write_entry(tmp, value, record={"version": "v1"})
        assert store.has_version(asset, "v1")
    loaded = read_entry(store._get_path("frame", "v1"), asset="frame")
    pd.testing.assert_frame_equal(loaded, df)
    assert loaded.dtypes.to_dict() == df.dtypes.to_dict()  # int32, int16, float32 kept
    raw = torch.load(store._get_path("ckpt", "v1") / "value.pt", weights_only=True)
    torch.testing.assert_close(raw["weight"], state["weight"])
    assert raw["meta"] == state["meta"]
    assert read_entry(store._get_path("summary", "v1"), asset="summary") == {"a": [1.5, None]}
    with pytest.raises(StoreError, match="numpy"):
        with store.staging("bad", "v1") as tmp:
            write_entry(tmp, {"w": torch.zeros(1), "arr": np.zeros(2)})
    assert not store._get_path("bad", "v1").exists()


def test_interrupted_write_leaves_no_version(tmp_path):
    store = VersionedIOManager(base_dir=str(tmp_path / "store"))
    with pytest.raises(KeyboardInterrupt):
        with store.staging("numbers", "v1") as tmp:
            (tmp / "value.parquet").write_bytes(b"half")
            raise KeyboardInterrupt
    assert not store._get_path("numbers", "v1").exists()
    assert list((tmp_path / "store" / "numbers").iterdir()) == []
    # A writer killed outright leaves its temp dir: it is never taken for the version.
    (tmp_path / "store" / "numbers" / ".tmp-v1-dead").mkdir()
    assert store.finished_entry("numbers", "v1") is None


def test_first_run_computes_then_cache_hits(instance):
    lineage.git_state.cache_clear()  # the commit as of now, not of an earlier test
    first = run(instance, numbers={"seed": 1})
    assert CALLS == {"numbers": 1, "total": 1}
    second = run(instance, numbers={"seed": 1})
    assert CALLS == {"numbers": 1, "total": 1}  # nothing recomputed
    for name in ("numbers", "total"):
        assert version(first, name) == version(second, name) == meta(first, name, "cache_key")
        assert meta(first, name, "cache_hit") is False
        assert meta(second, name, "cache_hit") is True
    assert meta(second, "numbers", "rows") == 8  # recorded metadata is replayed
    assert meta(second, "numbers", "mean_x") == pytest.approx(meta(first, "numbers", "mean_x"))
    assert "data:image/png;base64," in meta(second, "numbers", "figure_values")
    assert meta(second, "numbers", "table_head") == meta(first, "numbers", "table_head")
    assert meta(first, "numbers", "mlflow_url").endswith(meta(first, "numbers", "mlflow_run_id"))
    messages = [entry.user_message for entry in instance.all_logs(first.run_id)]
    # The first call is reported at once (a sign of life), the rest throttled by time.
    assert "numbers: step 0, 0 s elapsed; loss=1 diverged=nan" in messages

    client = mlflow_client()
    runs = {}
    for result in (first, second):
        for name in ("numbers", "total"):
            mlflow_run = client.get_run(meta(result, name, "mlflow_run_id"))
            assert mlflow_run.info.status == "FINISHED"
            assert mlflow_run.info.run_name == name
            assert all(tag in mlflow_run.data.tags for tag in TAGS)
            assert mlflow_run.data.tags["dagster.run_id"] == result.run_id
            assert mlflow_run.data.tags["mrdiff.cache_key"] == version(result, name)
            runs[result.run_id, name] = mlflow_run
    numbers_run, total_run = runs[first.run_id, "numbers"], runs[first.run_id, "total"]
    hit_run = runs[second.run_id, "numbers"]
    assert numbers_run.data.tags["mrdiff.cache_hit"] == "false"
    assert hit_run.data.tags["mrdiff.cache_hit"] == "true"
    assert hit_run.data.tags["mrdiff.source_run_id"] == numbers_run.info.run_id
    assert hit_run.data.params == numbers_run.data.params == {"seed": "1", "size": "8"}
    # Inputs name the run that computed them, also when the upstream was a cache hit.
    for result in (first, second):
        total_tags = runs[result.run_id, "total"].data.tags
        assert total_tags["mrdiff.upstream.numbers"] == numbers_run.info.run_id
    assert "mrdiff.upstream.numbers" not in numbers_run.data.tags
    # Each input is an MLflow dataset: digest = the upstream's data version (MLflow keeps 36
    # characters, the whole version is an input tag), source = the stored value file.
    numbers_version = version(first, "numbers")
    for result in (first, second):
        (dataset_input,) = runs[result.run_id, "total"].inputs.dataset_inputs
        dataset = dataset_input.dataset
        assert (dataset.name, dataset.digest) == ("numbers", numbers_version[:36])
        assert json.loads(dataset.source) == {
            "uri": (home.store_root() / "numbers" / numbers_version / "value.parquet").as_uri()
        }
        input_tags = {t.key: t.value for t in dataset_input.tags}
        assert input_tags["mrdiff.data_version"] == numbers_version
        assert input_tags["mrdiff.source_run_id"] == numbers_run.info.run_id
    assert numbers_run.inputs.dataset_inputs == []  # no upstream
    # Source tags: the defining module and, in a git checkout, its commit.
    checkout = (home.REPO_ROOT / ".git").exists()
    commit = git_head() if checkout else None
    for mlflow_run in runs.values():
        tags = mlflow_run.data.tags
        assert tags["mlflow.source.name"] == "tests/test_pipeline_backbone.py"
        assert tags.get("mlflow.source.git.commit") == commit
        assert tags["mrdiff.pid"] == str(os.getpid())
        assert tags["mrdiff.home"] == str(home.mrdiff_home())
    experiment = client.get_experiment(numbers_run.info.experiment_id)
    assert experiment.tags["mlflow.experimentKind"] == "custom_model_development"

    run_id = numbers_run.info.run_id
    assert [a.path for a in client.list_artifacts(run_id, "figures")] == ["figures/values.png"]
    assert [a.path for a in client.list_artifacts(run_id, "asset")] == ["asset/value.parquet"]
    assert [a.path for a in client.list_artifacts(run_id, "tables")] == ["tables/head.md"]
    assert [a.path for a in client.list_artifacts(total_run.info.run_id, "asset")] == [
        "asset/value.json"
    ]
    losses = [m.value for m in client.get_metric_history(run_id, "loss")]
    assert losses == [1.0, 0.5, pytest.approx(1 / 3)]
    assert client.get_metric_history(run_id, "diverged") == []  # NaN is skipped

    path = meta(first, "numbers", "path")
    assert path == str(home.store_root() / "numbers" / version(first, "numbers"))
    assert json.loads(open(f"{path}/record.json").read())["mlflow_run_id"] == run_id


def test_a_change_recomputes_exactly_what_it_reaches(instance):
    base = run(instance)
    run(instance, total={"scale": 2.0})  # downstream config only
    assert CALLS == {"numbers": 1, "total": 2}
    changed = run(instance, numbers={"size": 5})  # upstream config: both
    assert CALLS == {"numbers": 2, "total": 3}
    assert version(changed, "total") != version(base, "total")
    back = run(instance)  # the original config: both are cache hits again
    assert CALLS == {"numbers": 2, "total": 3}
    assert version(back, "total") == version(base, "total")
    recoded = run(instance, code=("2", "1"))  # upstream code version: both
    assert CALLS == {"numbers": 3, "total": 4}
    # Same value, but the key follows the code version, and the downstream key follows it.
    assert version(recoded, "numbers") != version(base, "numbers")
    assert version(recoded, "total") != version(base, "total")


def test_downstream_alone_loads_the_stored_upstream(instance):
    run(instance, numbers={"seed": 4, "size": 6})
    alone = run(instance, select=("total",), total={"scale": 3.0})
    assert CALLS == {"numbers": 1, "total": 2}
    expected = float(numbers_frame(4, 6)["x"].sum()) * 3.0
    assert load_latest(instance, "total") == {"total": pytest.approx(expected)}
    assert meta(alone, "total", "cache_hit") is False
    # An upstream declared with deps= is read lazily inside compute.
    lazy = run(instance, select=("row_count",))
    assert CALLS["row_count"] == 1 and load_latest(instance, "row_count")["rows"] == 6
    run(instance, select=("row_count",))
    assert CALLS["row_count"] == 1
    assert meta(lazy, "row_count", "path").endswith(version(lazy, "row_count"))


def test_crash_in_compute_leaves_no_entry_and_a_failed_run(instance):
    CRASH["numbers"] = True
    failed = run(instance, raise_on_error=False)
    assert not failed.success
    assert not (home.store_root() / "numbers").exists()
    client = mlflow_client()
    exp = client.get_experiment_by_name("mrdiff")
    (crashed,) = client.search_runs([exp.experiment_id])
    assert crashed.info.status == "FAILED"
    assert crashed.data.tags["dagster.run_id"] == failed.run_id

    CRASH["numbers"] = False
    fine = run(instance)
    assert fine.success and CALLS == {"numbers": 2, "total": 1}
    assert (
        mat(fine, "numbers").tags["dagster/data_version"] == crashed.data.tags["mrdiff.cache_key"]
    )


def test_corrupted_parquet_is_reported_and_then_recomputed(instance):
    first = run(instance)
    value_file = home.store_root() / "numbers" / version(first, "numbers") / "value.parquet"
    value_file.write_bytes(b"PAR1 not really parquet")
    with pytest.raises(Exception) as info:
        run(instance, select=("total",), total={"scale": 5.0})
    chain, exc = [], info.value
    while exc is not None:
        chain.append(str(exc))
        exc = exc.__cause__
    assert any("'numbers'" in text and str(value_file) in text for text in chain), chain
    # Rematerialising notices the broken entry, moves it aside and recomputes the version.
    again = run(instance)
    assert CALLS["numbers"] == 2 and version(again, "numbers") == version(first, "numbers")
    pd.testing.assert_frame_equal(load_latest(instance, "numbers"), numbers_frame(0, 8))


def test_unreachable_tracking_server_fails_fast(monkeypatch):
    for name in ("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "MLFLOW_HTTP_REQUEST_TIMEOUT"):
        monkeypatch.setenv(name, "placeholder")  # so that teardown restores the variables
        monkeypatch.delenv(name)
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    tracking = MlflowTracking(tracking_uri=f"http://127.0.0.1:{port}")
    start = time.monotonic()
    with pytest.raises(TrackingUnavailable, match=f"127.0.0.1:{port}"):
        with tracking.open_run(asset_key="numbers", tags={}, params={}):
            pass
    assert time.monotonic() - start < 15
