"""Shared fixtures: an isolated mrdiff home with a real MLflow sqlite store."""

import os
import shutil
from pathlib import Path

import pytest


def pytest_configure(config):
    """Each pytest-xdist worker's torch takes one thread, whatever a stage asks for (the
    stages ask for two): two workers on two cores with two threads each oversubscribe them,
    as two sweep runs did (docs/decisions.md, "Operating it")."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        from mrdiff.numerics import cap_torch_threads

        cap_torch_threads(1)


def pytest_collection_modifyitems(items):
    """The files marked slow first, each file's tests in their order: pytest-xdist hands the
    files to its workers in this order, and short files left for the end keep both busy to
    the last minute instead of one waiting out a long file."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="session")
def _mlflow_template_db(tmp_path_factory) -> Path:
    """An empty MLflow database with its tables created once (~1.5 s of migrations)."""
    from mlflow import MlflowClient

    db = tmp_path_factory.mktemp("mlflow-template") / "mlflow.db"
    MlflowClient(tracking_uri=f"sqlite:///{db}").search_experiments()
    return db


@pytest.fixture
def mrdiff_home(tmp_path, monkeypatch, _mlflow_template_db) -> Path:
    """``MRDIFF_HOME`` in tmp_path with a fresh MLflow sqlite store; returns the home."""
    return fresh_home(tmp_path / "mrdiff-home", monkeypatch, _mlflow_template_db)


def fresh_home(home: Path, monkeypatch, mlflow_template: Path) -> Path:
    """An empty home with its own MLflow store (a copy of the template), made the current
    one through the environment."""
    home.mkdir()
    shutil.copy(mlflow_template, home / "mlflow.db")
    monkeypatch.setenv("MRDIFF_HOME", str(home))
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{home / 'mlflow.db'}")
    monkeypatch.setenv("DAGSTER_HOME", str(home / "dagster"))
    return home


@pytest.fixture
def instance(mrdiff_home):
    """A real Dagster instance (SQLite storage) in the isolated home."""
    import dagster as dg

    from pipeline import home

    with dg.DagsterInstance.local_temp(
        str(home.dagster_home()), overrides={"telemetry": {"enabled": False}}
    ) as inst:
        yield inst
