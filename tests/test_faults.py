"""Fault paths of the pipeline under real Dagster, MLflow and the store.

A module fixture starts a real MLflow tracking server and runs the tiny six-asset pipeline
against it once; the tracking, unreachable-server and corrupted-value tests share that run.
The race test starts worker processes of this very file (``python test_faults.py worker``).
"""

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import dagster as dg
import pandas as pd
import pytest
from mlflow import MlflowClient
from tiny_profile import TINY_PIPELINE_OPS

from pipeline import home
from pipeline.definitions import defs
from pipeline.stage import StageResult
from pipeline.stage import materialize as materialize_stage
from pipeline.storage import (
    RECORD,
    StoreError,
    VersionedIOManager,
    load_latest,
    read_entry,
    write_entry,
)
from pipeline.tracking import HTTP_ENV_DEFAULTS, MlflowTracking

pytestmark = pytest.mark.slow

# Every asset and check of the code location, as `make run` materialises them.
ASSETS = list(defs.assets)
CHECKS = list(defs.asset_checks)
NAMES = [a.key.to_user_string() for a in ASSETS]
MLFLOW = Path(sys.executable).with_name("mlflow")
SERVER_START_S = 60


def free_port() -> int:
    """A port nobody listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def materialize(instance, *select: str, **changes: dict):
    """The real assets and checks on the tiny profile; ``changes``: op -> config fields."""
    ops = {
        name: {"config": {**op["config"], **changes.get(name, {})}}
        for name, op in TINY_PIPELINE_OPS.items()
    }
    if select:  # Dagster takes config only for the selected assets and their checks
        ops = {k: v for k, v in ops.items() if any(k == s or k.startswith(f"{s}_") for s in select)}
    return dg.materialize(
        [*ASSETS, *CHECKS],
        instance=instance,
        selection=list(select) or None,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={"ops": ops},
        raise_on_error=False,
    )


def latest(instance, name: str) -> tuple[Path, str]:
    """Store directory and data version of the asset's latest materialisation."""
    mat = instance.get_latest_materialization_event(dg.AssetKey(name)).asset_materialization
    return Path(mat.metadata["path"].value), mat.tags["dagster/data_version"]


def only_mat(result, name: str):
    (mat,) = result.asset_materializations_for_node(name)
    return mat


def error_chain(result, node: str) -> list[str]:
    """``Class: message`` of a failed step's error and everything it was raised from."""
    error, chain = result.failure_data_for_node(node).error, []
    while error is not None:
        chain.append(f"{error.cls_name}: {error.message}")
        error = error.cause or error.context
    return chain


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.fixture(scope="module")
def server(tmp_path_factory, _mlflow_template_db):
    """A real ``mlflow server`` on a free port (its URL and artifact directory)."""
    root = tmp_path_factory.mktemp("mlflow-server")
    shutil.copy(_mlflow_template_db, root / "server.db")  # its tables exist: a faster start
    port, log = free_port(), root / "server.log"
    cmd = [str(MLFLOW), "server", "--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    cmd += ["--backend-store-uri", f"sqlite:///{root / 'server.db'}"]
    cmd += ["--artifacts-destination", str(root / "artifacts")]
    # Without this the server also starts a job runner and eight queue consumers.
    env = {**os.environ, "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            cmd, cwd=root, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as response:
                    if response.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                tail = log.read_text(errors="replace")[-3000:]
                pytest.fail(f"mlflow server did not answer {url}/health: {tail}")
            time.sleep(0.5)
        yield SimpleNamespace(url=url, artifacts=root / "artifacts")
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="module")
def served(server, tmp_path_factory):
    """The whole tiny pipeline run once with MLFLOW_TRACKING_URI at the server."""
    root = tmp_path_factory.mktemp("served-home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MRDIFF_HOME", str(root))
        mp.setenv("DAGSTER_HOME", str(root / "dagster"))
        mp.setenv("MLFLOW_TRACKING_URI", server.url)
        for name in HTTP_ENV_DEFAULTS:  # MlflowTracking sets them; teardown restores them
            mp.setenv(name, "placeholder")
            mp.delenv(name)
        with dg.DagsterInstance.local_temp(
            str(home.dagster_home()), overrides={"telemetry": {"enabled": False}}
        ) as instance:
            result = materialize(instance)
            failures = result.get_step_failure_events()
            assert result.success, [f.event_specific_data.error.to_string() for f in failures]
            yield SimpleNamespace(
                url=server.url,
                artifacts=server.artifacts,
                home=root,
                instance=instance,
                result=result,
            )


def test_every_run_lands_on_the_tracking_server(served):
    client = MlflowClient(tracking_uri=served.url)
    exp = client.get_experiment_by_name("mrdiff")
    runs = client.search_runs(
        [exp.experiment_id], filter_string=f"tags.`dagster.run_id` = '{served.result.run_id}'"
    )
    assert sorted(r.info.run_name for r in runs) == sorted(NAMES)
    by_id = {r.info.run_id: r for r in runs}
    for name in NAMES:
        mat = only_mat(served.result, name)
        run = by_id[mat.metadata["mlflow_run_id"].value]
        assert run.info.run_name == name and run.info.status == "FINISHED"
        assert run.data.tags["mrdiff.cache_key"] == mat.tags["dagster/data_version"]
        # Artifacts went through the server's proxy, and are listed by it.
        record = json.loads(Path(mat.metadata["path"].value, RECORD).read_text())
        listed = [a.path for a in client.list_artifacts(run.info.run_id, "asset")]
        assert listed == [f"asset/{record['value_file']}"]
        assert client.list_artifacts(run.info.run_id, "figures"), name
        # mlflow-artifacts:/<path> is <path> under the server's --artifacts-destination.
        proxied = run.info.artifact_uri.removeprefix("mlflow-artifacts:/")
        assert (served.artifacts / proxied / "asset" / record["value_file"]).is_file()
        expected = f"{served.url}/#/experiments/{exp.experiment_id}/runs/{run.info.run_id}"
        assert mat.metadata["mlflow_url"].value == expected
    # Nothing was tracked locally instead.
    assert not (served.home / "mlflow.db").exists()
    assert not (served.home / "mlartifacts").exists()


def test_unreachable_tracking_server_fails_fast_and_loses_nothing(served, monkeypatch):
    path, version = latest(served.instance, "single_agent_policy")
    before = sorted(p.name for p in path.parent.iterdir())
    uri = f"http://127.0.0.1:{free_port()}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    start = time.monotonic()
    # A new seed is a cache miss: the failure must come before any training.
    seeded = {"ppo": {**TINY_PIPELINE_OPS["single_agent_policy"]["config"]["ppo"], "seed": 1}}
    result = materialize(served.instance, "single_agent_policy", single_agent_policy=seeded)
    elapsed = time.monotonic() - start
    assert not result.success
    assert elapsed < 30, elapsed
    chain = error_chain(result, "single_agent_policy")
    (clear,) = [text for text in chain if text.startswith("TrackingUnavailable")]
    assert uri in clear and "start the server or unset MLFLOW_TRACKING_URI" in clear
    assert sorted(p.name for p in path.parent.iterdir()) == before
    assert latest(served.instance, "single_agent_policy") == (path, version)
    assert isinstance(load_latest(served.instance, "single_agent_policy"), dict)


def test_an_entry_broken_twice_is_moved_aside_twice(tmp_path):
    store = VersionedIOManager(base_dir=str(tmp_path))
    for _ in range(2):  # within the same second
        with store.staging("summary", "v1") as tmp:
            write_entry(tmp, {"a": 1.5}, record={"version": "v1"})
        truncate(store.version_dir("summary", "v1") / "value.json")
        assert store.finished_entry("summary", "v1") is None
    aside = [p for p in (tmp_path / "summary").iterdir() if p.name.startswith(".corrupt-")]
    assert len(aside) == 2 and not store.version_dir("summary", "v1").exists()


def test_truncated_values_are_named_then_recomputed(served):
    # In this order: the checkpoint's case needs the tiny profile's checkpoint as the latest.
    cases = [
        ("diffusion_checkpoint", "value.pt", "guided_plans", {"repeats": 1}),
        ("trajectories", "value.parquet", "diffusion_checkpoint", {"seed": 1}),
    ]
    instance = served.instance
    for broken, value_file, reader, change in cases:
        path, version = latest(instance, broken)
        stored = path / value_file
        truncate(stored)
        # A downstream cache miss reads the broken value: the error names asset and file.
        failed = materialize(instance, reader, **{reader: change})
        assert not failed.success, broken
        chain = error_chain(failed, reader)
        (named,) = [t for t in chain if t.startswith("StoreError")]
        assert f"asset {broken!r}" in named and str(stored) in named
        assert f"materialise {broken!r} again" in named
        # Rematerialising moves the broken entry aside and recomputes the same version.
        again = materialize(instance, broken)
        assert again.success, broken
        mat = only_mat(again, broken)
        assert mat.metadata["cache_hit"].value is False
        assert latest(instance, broken) == (path, version)
        (aside,) = [p for p in path.parent.iterdir() if p.name.startswith(".corrupt-")]
        assert (aside / value_file).stat().st_size < stored.stat().st_size
        load_latest(instance, broken)  # verifies the checksum
        downstream = materialize(instance, reader, **{reader: change})
        assert downstream.success, broken
        assert only_mat(downstream, reader).metadata["cache_hit"].value is False


@pytest.mark.parametrize("value_file", ["value.pt", "value.parquet"])
def test_unloadable_value_with_a_matching_checksum_is_a_store_error(served, tmp_path, value_file):
    """A file damaged before its checksum was taken fails to load as a StoreError too."""
    name = {"value.pt": "diffusion_checkpoint", "value.parquet": "trajectories"}[value_file]
    path, _ = latest(served.instance, name)
    copy = tmp_path / "entry"
    copy.mkdir()
    truncated = copy / value_file
    truncated.write_bytes((path / value_file).read_bytes()[:1000])
    record = json.loads((path / RECORD).read_text())
    record["sha256"] = hashlib.sha256(truncated.read_bytes()).hexdigest()
    (copy / RECORD).write_text(json.dumps(record))
    with pytest.raises(StoreError, match=f"asset '{name}': cannot load stored value file") as info:
        read_entry(copy, asset=name)
    assert str(truncated) in str(info.value)


class RaceConfig(dg.Config):
    seed: int = 0


def race_asset(barrier: Path, parties: int) -> dg.AssetsDefinition:
    """A small asset whose compute waits until every writer is past its cache lookup."""

    @dg.asset(code_version="1")
    def race_value(
        context: dg.AssetExecutionContext, config: RaceConfig, mlflow: MlflowTracking
    ) -> dg.Output:
        def compute(log):
            (barrier / context.run.run_id).touch()
            deadline = time.monotonic() + 90
            while len(list(barrier.iterdir())) < parties:
                if time.monotonic() > deadline:
                    raise TimeoutError("the other writers never reached compute")
                time.sleep(0.02)
            log(0, {"seed": config.seed})
            # The writer in every row: an entry mixed from two writers would show both.
            frame = pd.DataFrame({"seed": [config.seed] * 1000, "writer": context.run.run_id})
            return StageResult(frame)

        return materialize_stage(context, mlflow, config=config, compute=compute)

    return race_value


def write_race_value(instance, seed: int, barrier: Path, parties: int) -> dict:
    """One writer: materialise race_value; what it got, as JSON-able data."""
    result = dg.materialize(
        [race_asset(barrier, parties)],
        instance=instance,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config=dg.RunConfig({"race_value": RaceConfig(seed=seed)}),
        raise_on_error=False,
    )
    out = {"success": result.success, "dagster_run_id": result.run_id}
    if result.success:
        mat = only_mat(result, "race_value")
        out.update({k: mat.metadata[k].value for k in ("path", "mlflow_run_id")})
        out["source_run_id"] = mat.metadata["mlflow_source_run_id"].value
        out["version"] = mat.tags["dagster/data_version"]
    return out


def test_concurrent_materialisations_do_not_clobber(instance, tmp_path):
    """Two worker processes race for one cache key while this process writes another."""
    # The instance fixture created Dagster's sqlite tables; the workers share them.
    (home.dagster_home() / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    worker = [sys.executable, __file__, "worker", "0", str(barrier), "3"]
    procs = [
        subprocess.Popen(worker, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    try:
        c = write_race_value(instance, 1, barrier, 3)
        outs = []
        for proc in procs:
            stdout, stderr = proc.communicate(timeout=240)
            assert proc.returncode == 0, stderr[-3000:]
            outs.append(json.loads(stdout.strip().splitlines()[-1]))
    finally:
        for proc in procs:
            proc.kill()
    a, b = outs
    outs.append(c)
    assert all(out["success"] for out in outs), outs
    assert a["version"] == b["version"] != c["version"]
    # One committed directory per key, complete and verified; no temp dir left behind.
    root = home.store_root() / "race_value"
    assert sorted(p.name for p in root.iterdir()) == sorted({a["version"], c["version"]})
    for out in outs:
        assert out["path"] == str(root / out["version"])
        record = json.loads(Path(out["path"], RECORD).read_text())
        frame = read_entry(Path(out["path"]), asset="race_value", expected_version=out["version"])
        assert set(frame.writer) == {record["dagster_run_id"]}
        # What Dagster says the value came from is the run whose value is stored.
        assert out["source_run_id"] == record["mlflow_run_id"]
    assert a["source_run_id"] in {a["mlflow_run_id"], b["mlflow_run_id"]}
    # Each writer has its own finished MLflow run, tagged with its own Dagster run.
    client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
    assert len({out["mlflow_run_id"] for out in outs}) == 3
    for out in outs:
        run = client.get_run(out["mlflow_run_id"])
        assert run.info.status == "FINISHED"
        assert run.data.tags["dagster.run_id"] == out["dagster_run_id"]
        assert run.data.tags["mrdiff.cache_hit"] == "false"  # both racers really computed
        assert (
            run.data.tags.get("mrdiff.source_run_id", out["mlflow_run_id"])
            == (out["source_run_id"])
        )
    events = instance.fetch_materializations(dg.AssetKey("race_value"), limit=10).records
    assert sorted(e.run_id for e in events) == sorted(out["dagster_run_id"] for out in outs)


if __name__ == "__main__" and sys.argv[1:2] == ["worker"]:
    seed, barrier, parties = int(sys.argv[2]), Path(sys.argv[3]), int(sys.argv[4])
    with dg.DagsterInstance.get() as shared:
        print(json.dumps(write_race_value(shared, seed, barrier, parties)))
