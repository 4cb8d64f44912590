"""The pipeline on the shipped deploy/dagster.yaml: Dagster and MLflow both on PostgreSQL.

Needs a PostgreSQL server and a role that may create databases, given as
``MRDIFF_TEST_POSTGRES_URL=postgresql://user:password@host:port`` (``eval "$(.ci/start-postgres)"``
starts a throwaway one). Skipped without it, except under CI, where that is a failure.
The module makes a fresh pair of databases and drops them afterwards.
"""

import json
import os
import shutil
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import dagster as dg
import pytest
import yaml
from contracts import ASSETS
from tiny_profile import write_tiny_config

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parent.parent
DEPLOY_YAML = REPO / "deploy" / "dagster.yaml"
# The dagster script beside the interpreter running pytest (.venv/bin).
DAGSTER = Path(sys.executable).with_name("dagster")
# SQLAlchemy 2.1 reads a bare postgresql:// as psycopg 3; the deploy extra ships psycopg2.
SQLALCHEMY_SCHEME = "postgresql+psycopg2"


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


@pytest.fixture(scope="module")
def postgres_url() -> str:
    url = os.environ.get("MRDIFF_TEST_POSTGRES_URL", "").strip()
    if not url:
        reason = (
            "MRDIFF_TEST_POSTGRES_URL is not set; start a throwaway server with "
            '`eval "$(.ci/start-postgres)"`'
        )
        if _in_ci():
            pytest.fail(f"CI is set but {reason}", pytrace=False)
        pytest.skip(reason)
    return url.rstrip("/")


@dataclass
class Deployment:
    server: str  # postgresql://user:password@host:port, no database
    dagster_db: str
    mlflow_db: str
    mrdiff_home: Path
    dagster_home: Path
    env: dict[str, str]
    instance: Any = None  # the DagsterInstance on dagster_home, while the module runs

    @property
    def mlflow_uri(self) -> str:
        return f"{SQLALCHEMY_SCHEME}://{urlsplit(self.server).netloc}/{self.mlflow_db}"

    def connect(self, db: str):
        import psycopg2

        return psycopg2.connect(f"{self.server}/{db}", connect_timeout=10)

    def materialize(self, select: str, config: Path) -> str:
        """``dagster asset materialize`` as a user would type it; returns the new run's id."""
        before = {r.run_id for r in self.instance.get_runs()}
        proc = subprocess.run(
            [str(DAGSTER), "asset", "materialize", "-m", "pipeline"]
            + ["--select", select, "-c", str(config)],
            cwd=REPO,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert proc.returncode == 0, f"materialize {select} failed:\n{proc.stderr[-6000:]}"
        new = [r for r in self.instance.get_runs() if r.run_id not in before]
        assert len(new) == 1, f"expected one new Dagster run, found {len(new)}"
        return new[0].run_id


@pytest.fixture(scope="module")
def deployment(postgres_url, tmp_path_factory):
    import psycopg2

    server = urlsplit(postgres_url)
    base = f"{server.scheme}://{server.netloc}"
    name = f"mrdiff_test_{uuid.uuid4().hex[:10]}"
    try:
        admin = psycopg2.connect(f"{base}/postgres", connect_timeout=10)
    except psycopg2.OperationalError as exc:
        pytest.fail(f"cannot reach MRDIFF_TEST_POSTGRES_URL: {exc}", pytrace=False)
    admin.autocommit = True  # CREATE/DROP DATABASE refuse to run inside a transaction
    dbs = [f"{name}_dagster", f"{name}_mlflow"]
    with admin.cursor() as cur:
        for db in dbs:
            cur.execute(f'CREATE DATABASE "{db}"')

    root = tmp_path_factory.mktemp("deploy")
    mrdiff_home = root / "mrdiff-home"
    dagster_home = root / "dagster-home"
    dagster_home.mkdir(parents=True)
    # The shipped file itself; only the environment differs from a real deployment.
    shutil.copy(DEPLOY_YAML, dagster_home / "dagster.yaml")
    pg_env = {
        "DAGSTER_PG_HOST": server.hostname,
        "DAGSTER_PG_PORT": str(server.port or 5432),
        "DAGSTER_PG_USER": server.username or "",
        "DAGSTER_PG_PASSWORD": server.password or "",
        "DAGSTER_PG_DB": dbs[0],
    }
    dep = Deployment(base, dbs[0], dbs[1], mrdiff_home, dagster_home, env={})
    dep.env = {
        **os.environ,
        **pg_env,
        "MRDIFF_HOME": str(mrdiff_home),
        "DAGSTER_HOME": str(dagster_home),
        "MLFLOW_TRACKING_URI": dep.mlflow_uri,
    }
    with pytest.MonkeyPatch.context() as mp:
        for key, value in pg_env.items():  # the instance below reads the same env vars
            mp.setenv(key, value)
        with dg.DagsterInstance.from_config(str(dagster_home)) as instance:
            dep.instance = instance
            yield dep
    with admin.cursor() as cur:
        for db in dbs:
            # FORCE: the MLflow client of this process still holds pooled connections.
            cur.execute(f'DROP DATABASE IF EXISTS "{db}" WITH (FORCE)')
    admin.close()


def tiny_config(path: Path, select: list[str] | None = None, **guided_plans) -> Path:
    """The tiny profile as run-config YAML, for the selected assets and their checks only
    (Dagster rejects config of ops outside the run), ``guided_plans`` fields overridden."""
    write_tiny_config(path)
    ops = yaml.safe_load(path.read_text())["ops"]
    # The profile leaves the policy check at the paper threshold, which a 40k-step policy
    # misses, and the check blocks everything downstream.
    ops.setdefault("single_agent_policy_held_out_success", {"config": {"min_success": 0.0}})
    ops["guided_plans"]["config"].update(guided_plans)
    if select is not None:  # a check op is named <asset>_<check>
        ops = {k: v for k, v in ops.items() if any(k == a or k.startswith(a + "_") for a in select)}
    path.write_text(yaml.safe_dump({"ops": ops}, sort_keys=False))
    return path


def materialisations(dep: Deployment, run_id: str) -> dict[str, object]:
    """Asset key -> AssetMaterialization of one run, read through the instance."""
    out = {}
    for entry in dep.instance.all_logs(run_id, of_type=dg.DagsterEventType.ASSET_MATERIALIZATION):
        mat = entry.asset_materialization
        out[mat.asset_key.to_user_string()] = mat
    return out


def meta(mat, key: str):
    return mat.metadata[key].value


def rows(dep: Deployment, db: str, sql: str, *args) -> list[tuple]:
    with dep.connect(db) as conn, conn.cursor() as cur:
        cur.execute(sql, args)
        return cur.fetchall()


def mlflow_runs(dep: Deployment, dagster_run_id: str) -> dict[str, object]:
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=dep.mlflow_uri)
    exp = client.get_experiment_by_name("mrdiff")
    assert exp is not None, "no experiment 'mrdiff' in the Postgres MLflow store"
    runs = client.search_runs(
        [exp.experiment_id], f"tags.`dagster.run_id` = '{dagster_run_id}'", max_results=100
    )
    by_name = {r.info.run_name: r for r in runs}
    names = [r.info.run_name for r in runs]
    assert len(by_name) == len(runs), f"duplicate MLflow run names: {names}"
    return by_name


@dataclass
class FirstRun:
    run_id: str
    cache_keys: dict[str, str]


@pytest.fixture(scope="module")
def first_run(deployment) -> FirstRun:
    config = tiny_config(deployment.mrdiff_home.parent / "tiny.yaml")
    run_id = deployment.materialize("*", config)
    mats = materialisations(deployment, run_id)
    return FirstRun(run_id, {a: meta(m, "cache_key") for a, m in mats.items()})


def test_whole_pipeline_is_recorded_in_postgres(deployment, first_run):
    dep, run_id = deployment, first_run.run_id
    assert type(dep.instance.run_coordinator).__name__ == "QueuedRunCoordinator"

    # Dagster: the run and one materialisation per asset, as rows in the Postgres tables.
    assert rows(dep, dep.dagster_db, "SELECT status FROM runs WHERE run_id = %s", run_id) == [
        ("SUCCESS",)
    ]
    keys = rows(
        dep,
        dep.dagster_db,
        "SELECT asset_key FROM event_logs WHERE run_id = %s "
        "AND dagster_event_type = 'ASSET_MATERIALIZATION'",
        run_id,
    )
    assert sorted(json.loads(k)[0] for (k,) in keys) == sorted(ASSETS)
    mats = materialisations(dep, run_id)
    assert sorted(mats) == sorted(ASSETS)
    assert {a: meta(m, "cache_hit") for a, m in mats.items()} == dict.fromkeys(ASSETS, False)
    # Nothing fell back to the local SQLite stores.
    assert not list(dep.dagster_home.rglob("*.db")), "Dagster wrote SQLite files"
    assert not (dep.mrdiff_home / "mlflow.db").exists(), "MLflow wrote the local SQLite store"

    # MLflow: one finished run per asset in the Postgres store, linked from its materialisation.
    runs = mlflow_runs(dep, run_id)
    assert sorted(runs) == sorted(ASSETS)
    for asset, run in runs.items():
        assert run.info.status == "FINISHED", asset
        assert run.data.tags["mrdiff.cache_hit"] == "false", asset
        assert run.data.tags["mrdiff.cache_key"] == first_run.cache_keys[asset], asset
        assert meta(mats[asset], "mlflow_run_id") == run.info.run_id, asset
    stored = rows(dep, dep.mlflow_db, "SELECT run_uuid FROM runs")
    assert {r.info.run_id for r in runs.values()} <= {u for (u,) in stored}


def test_partial_rerun_recomputes_only_the_changed_assets(deployment, first_run):
    dep = deployment
    # guided_plans gets a new guidance scale; mappo_critic, an unchanged upstream, comes along.
    select = ["mappo_critic", "guided_plans", "metric_table"]
    config = tiny_config(dep.mrdiff_home.parent / "rerun.yaml", select, guidance={"scale": 3.0})
    run_id = dep.materialize(",".join(select), config)

    mats = materialisations(dep, run_id)
    assert sorted(mats) == sorted(select)
    for asset in ("guided_plans", "metric_table"):
        assert meta(mats[asset], "cache_hit") is False, asset
        assert meta(mats[asset], "cache_key") != first_run.cache_keys[asset], asset
    assert meta(mats["mappo_critic"], "cache_hit") is True
    assert meta(mats["mappo_critic"], "cache_key") == first_run.cache_keys["mappo_critic"]
    # The assets outside the selection were not touched.
    for asset in ("single_agent_policy", "trajectories", "diffusion_checkpoint"):
        latest = dep.instance.get_latest_materialization_event(dg.AssetKey(asset))
        assert latest.run_id == first_run.run_id, asset

    runs = mlflow_runs(dep, run_id)
    assert {a: r.data.tags["mrdiff.cache_hit"] for a, r in runs.items()} == {
        "mappo_critic": "true",
        "guided_plans": "false",
        "metric_table": "false",
    }
    assert runs["mappo_critic"].data.tags["mrdiff.source_run_id"] == meta(
        materialisations(dep, first_run.run_id)["mappo_critic"], "mlflow_run_id"
    )
