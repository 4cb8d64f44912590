"""The MLflow resource: one run per materialisation (docs/architecture.md, "MLflow runs").

Everything goes through an explicit ``MlflowClient`` rather than MLflow's fluent API, whose
process-global active run does not mix with Dagster's executors.
"""

import dataclasses
import fcntl
import io
import json
import math
import os
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import dagster as dg
from mlflow import MlflowClient
from mlflow.entities import Metric, Param, RunStatus
from mlflow.exceptions import MlflowException
from pydantic import PrivateAttr

from pipeline import home
from pipeline.lineage import InputDataset, dataset_inputs, owner_tags, reap_dead_runs

# MLflow rejects longer param values (mlflow.utils.validation.MAX_PARAM_VAL_LENGTH).
MAX_PARAM_LENGTH = 6000
TRUNCATED = "...[truncated]"

# MLflow's HTTP defaults (7 retries, exponential backoff, 120 s timeout) make an unreachable
# server hang a materialisation for minutes; these fail in about two seconds instead.
HTTP_ENV_DEFAULTS = {
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "20",
}

# Metrics are buffered: one sqlite transaction per training step costs ~4 ms.
FLUSH_EVERY_S = 2.0
FLUSH_EVERY_N = 500
BATCH_METRICS = 1000  # MLflow's log_batch limits
BATCH_PARAMS = 100

# MLflow 3 opens an experiment without this tag in its GenAI view ("send your first trace").
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}


class TrackingUnavailable(RuntimeError):
    """The MLflow tracking store could not be reached."""


def _plain(value: Any) -> Any:
    """A dataclass or pydantic model (a Dagster Config) as plain dicts; anything else as is."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if hasattr(value, "model_dump"):
        return value.model_dump()
    return value


def flatten_params(config: Any, prefix: str = "") -> dict[str, str]:
    """Nested dicts/dataclasses as ``{"a.b.c": "value"}``, values cut to MLflow's limit."""
    out: dict[str, str] = {}
    for key, value in _plain(config).items():
        name = f"{prefix}{key}"
        value = _plain(value)
        if isinstance(value, Mapping) and value:
            out.update(flatten_params(value, prefix=f"{name}."))
            continue
        if isinstance(value, list | tuple | Mapping):
            text = json.dumps(value, default=str)
        else:
            text = str(value)
        if len(text) > MAX_PARAM_LENGTH:
            text = text[: MAX_PARAM_LENGTH - len(TRUNCATED)] + TRUNCATED
        out[name] = text
    return out


def _is_http(uri: str) -> bool:
    return uri.startswith(("http://", "https://"))


class TrackedRun:
    """An open MLflow run: metrics with steps, figures, the asset file, tables."""

    def __init__(self, client: MlflowClient, run_id: str, experiment_id: str, url: str):
        self.client = client
        self.run_id = run_id
        self.experiment_id = experiment_id
        self.url = url
        self._buffer: list[Metric] = []
        self._last_flush = time.monotonic()

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        """The mrdiff ``log(step, metrics)`` callback; NaN and inf are skipped."""
        now = int(time.time() * 1000)
        for name, raw in metrics.items():
            try:
                value = float(raw)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"metric {name!r} is not a number: {raw!r}") from exc
            if math.isfinite(value):
                self._buffer.append(Metric(name, value, now, int(step)))
        if (
            len(self._buffer) >= FLUSH_EVERY_N
            or time.monotonic() - self._last_flush > FLUSH_EVERY_S
        ):
            self.flush()

    def flush(self) -> None:
        """Send buffered metrics."""
        buffer, self._buffer = self._buffer, []
        for i in range(0, len(buffer), BATCH_METRICS):
            self.client.log_batch(self.run_id, metrics=buffer[i : i + BATCH_METRICS])
        self._last_flush = time.monotonic()

    def log_params(self, params: Mapping[str, str]) -> None:
        items = [Param(k, v) for k, v in params.items()]
        for i in range(0, len(items), BATCH_PARAMS):
            self.client.log_batch(self.run_id, params=items[i : i + BATCH_PARAMS])

    def set_tags(self, tags: Mapping[str, str]) -> None:
        for key, value in tags.items():
            self.client.set_tag(self.run_id, key, value)

    def log_artifact(self, path: str | Path, directory: str) -> None:
        """A local file as an artifact under ``directory/``."""
        self.client.log_artifact(self.run_id, str(path), directory)

    def log_figure(self, fig: Any, name: str) -> bytes:
        """A matplotlib figure as ``figures/<name>.png``; returns the PNG bytes."""
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi="figure", bbox_inches="tight")
        png = buf.getvalue()
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"{name}.png"
            path.write_bytes(png)
            self.log_artifact(path, "figures")
        return png

    def log_asset_file(self, path: str | Path) -> None:
        """The asset's stored value as an artifact under ``asset/``."""
        self.log_artifact(path, "asset")

    def log_table_markdown(self, text: str, name: str) -> None:
        """A markdown table as ``tables/<name>.md``."""
        self.client.log_text(self.run_id, text, f"tables/{name}.md")


class MlflowTracking(dg.ConfigurableResource):
    """MLflow tracking for mrdiff assets: one run per materialisation."""

    tracking_uri: str | None = None
    """MLflow tracking URI; None means ``$MLFLOW_TRACKING_URI`` or ``<home>/mlflow.db``."""
    experiment: str = "mrdiff"
    """Experiment every run goes to; created with the local artifact root when missing."""
    ui_url: str | None = None
    """Base URL of the MLflow UI for run links; None means the server itself when the
    tracking URI is http, else ``http://127.0.0.1:5000`` (``mlflow ui`` defaults)."""

    _experiment_id: str | None = PrivateAttr(default=None)
    _reaped: bool = PrivateAttr(default=False)

    def resolved_uri(self) -> str:
        return self.tracking_uri or home.mlflow_tracking_uri()

    def runs_url(self, experiment_id: str) -> str:
        """Link to the experiment's runs table in the MLflow UI."""
        uri = self.resolved_uri()
        base = self.ui_url or (uri if _is_http(uri) else "http://127.0.0.1:5000")
        return f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs"

    def run_url(self, experiment_id: str, run_id: str) -> str:
        """Link to a run in the MLflow UI."""
        return f"{self.runs_url(experiment_id)}/{run_id}"

    def connect(self) -> tuple[MlflowClient, str]:
        """A client on the tracking store and the experiment id (created when missing)."""
        uri = self.resolved_uri()
        if _is_http(uri):
            for name, value in HTTP_ENV_DEFAULTS.items():
                os.environ.setdefault(name, value)
        client = MlflowClient(tracking_uri=uri)
        if self._experiment_id is None:
            try:
                with _sqlite_lock(uri):
                    self._experiment_id = self._ensure_experiment(client)
            except TrackingUnavailable:
                raise
            except Exception as exc:
                raise TrackingUnavailable(
                    f"cannot reach MLflow tracking at {uri!r} ({type(exc).__name__}: {exc}); "
                    "start the server or unset MLFLOW_TRACKING_URI to track locally"
                ) from exc
        return client, self._experiment_id

    def _ensure_experiment(self, client: MlflowClient) -> str:
        exp = client.get_experiment_by_name(self.experiment)
        if exp is None:
            uri = self.resolved_uri()
            # A tracking server chooses (and may proxy) its own artifact store.
            location = None if _is_http(uri) else f"{home.mlflow_artifact_root()}/{self.experiment}"
            try:
                return client.create_experiment(
                    self.experiment, artifact_location=location, tags=EXPERIMENT_KIND
                )
            except MlflowException:
                # Another process created it first (no lock for non-sqlite stores).
                exp = client.get_experiment_by_name(self.experiment)
                if exp is None:
                    raise
        if exp.lifecycle_stage != "active":
            raise TrackingUnavailable(
                f"MLflow experiment {self.experiment!r} is deleted; restore it "
                f"(mlflow experiments restore --experiment-id {exp.experiment_id}) "
                "or configure another experiment"
            )
        # An experiment made before the tag existed gets it; one a user re-tagged keeps its.
        for key, value in EXPERIMENT_KIND.items():
            if key not in exp.tags:
                client.set_experiment_tag(exp.experiment_id, key, value)
        return exp.experiment_id

    @contextmanager
    def open_run(
        self,
        *,
        asset_key: str,
        tags: Mapping[str, str],
        params: Any,
        inputs: Sequence[InputDataset] = (),
    ) -> Iterator[TrackedRun]:
        """An MLflow run named ``asset_key``: FINISHED on success, FAILED on an error.

        ``params`` may be nested (dicts, dataclasses, Dagster configs); it is flattened.
        ``inputs`` are logged as the run's datasets. The run is tagged with this host, pid
        and home; the first run a resource opens closes this home's runs whose process died.
        """
        client, exp_id = self.connect()
        if not self._reaped:
            self._reaped = True
            for dead in reap_dead_runs(client, exp_id):
                dg.get_dagster_logger().warning(
                    f"MLflow run {self.run_url(exp_id, dead)} was left RUNNING by a killed "
                    "process; marked KILLED"
                )
        run = client.create_run(exp_id, run_name=asset_key, tags={**tags, **owner_tags()})
        run_id = run.info.run_id
        tracked = TrackedRun(client, run_id, exp_id, self.run_url(exp_id, run_id))
        try:
            tracked.log_params(flatten_params(params))
            datasets = dataset_inputs(inputs)
            if datasets:
                # A sqlite store checks, then inserts, each dataset row: two processes logging
                # the same upstream at once (sweep partitions) collide on its unique key.
                with _sqlite_lock(self.resolved_uri()):
                    client.log_inputs(run_id, datasets=datasets)
            yield tracked
            tracked.flush()
        except BaseException as exc:
            # KeyboardInterrupt and Dagster's run termination are not Exceptions.
            status = RunStatus.FAILED if isinstance(exc, Exception) else RunStatus.KILLED
            try:
                tracked.flush()
                client.set_terminated(run_id, RunStatus.to_string(status))
            except Exception:  # the original error matters more than the bookkeeping
                pass
            raise
        client.set_terminated(run_id, RunStatus.to_string(RunStatus.FINISHED))


@contextmanager
def _sqlite_lock(uri: str) -> Iterator[None]:
    """Serialise first contact with a sqlite store: two worker processes creating the
    tables or the experiment of a fresh database at once would collide."""
    if not uri.startswith("sqlite:///"):
        yield
        return
    db = Path(uri.removeprefix("sqlite:///"))
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(db.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
