"""What an MLflow run records about its origin: inputs, code, and the process that runs it.

- Inputs: each upstream value as an MLflow dataset (the runs table's Dataset column) whose
  digest is the upstream's data version (the cache key) and whose source is its stored file.
- Source: the asset's module and, in a git checkout, the commit (the Source column).
- Owner: host, pid and home, so that a later materialisation can tell a run whose process
  was killed outright (SIGKILL, a lost machine) from one still running, and close it.
"""

import functools
import os
import socket
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from mlflow import MlflowClient
from mlflow.data.dataset_source_registry import get_registered_sources
from mlflow.data.meta_dataset import MetaDataset
from mlflow.entities import DatasetInput, InputTag, RunStatus

from pipeline import home

# MLflow stores a dataset digest in 36 characters (mlflow.utils.validation
# MAX_DATASET_DIGEST_SIZE); a data version is a 64-character sha256, so the digest is its
# prefix and the whole version is an input tag and part of the source path.
DIGEST_LENGTH = 36
DATA_VERSION_TAG = "mrdiff.data_version"
INPUT_CONTEXT = "upstream"

HOST_TAG, PID_TAG, PID_START_TAG, HOME_TAG = (
    "mrdiff.host",
    "mrdiff.pid",
    "mrdiff.pid_start",
    "mrdiff.home",
)
KILLED_TAG = "mrdiff.killed_reason"


@dataclass(frozen=True)
class InputDataset:
    """One input of a materialisation: an upstream asset's stored value."""

    name: str
    data_version: str
    source: Path | None
    """The stored value file (or its directory); None when the upstream is not stored."""
    mlflow_run_id: str | None = None


def _local_source(uri: str):
    # MLflow registers its file source class dynamically (one per artifact scheme).
    for source in get_registered_sources():
        if source.__name__ == "LocalArtifactDatasetSource":
            return source(uri)
    raise RuntimeError("MLflow has no LocalArtifactDatasetSource registered")


def dataset_inputs(inputs: Sequence[InputDataset]) -> list[DatasetInput]:
    """The MLflow dataset inputs of the stored upstream values."""
    out = []
    for item in inputs:
        if item.source is None:
            continue
        dataset = MetaDataset(
            _local_source(item.source.resolve().as_uri()),
            name=item.name,
            digest=item.data_version[:DIGEST_LENGTH],
        )
        tags = [
            InputTag("mlflow.data.context", INPUT_CONTEXT),
            InputTag(DATA_VERSION_TAG, item.data_version),
        ]
        if item.mlflow_run_id:
            tags.append(InputTag("mrdiff.source_run_id", item.mlflow_run_id))
        with warnings.catch_warnings():  # MLflow warns about its own schema-less datasets
            warnings.simplefilter("ignore")
            out.append(DatasetInput(dataset._to_mlflow_entity(), tags=tags))
    return out


@functools.cache
def git_state() -> tuple[str, bool] | None:
    """(commit, dirty) of the repository checkout, or None when it is not a git checkout."""
    if not (home.REPO_ROOT / ".git").exists():
        return None
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=home.REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=home.REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return commit, bool(status.strip())


def source_tags(fn: Callable | None = None) -> dict[str, str]:
    """MLflow's source tags: the asset's module file, the git commit, the command."""
    tags = {"mlflow.source.type": "LOCAL"}
    module = sys.modules.get(getattr(fn, "__module__", ""), None)
    path = Path(getattr(module, "__file__", "") or sys.argv[0] or "unknown")
    try:
        tags["mlflow.source.name"] = str(path.resolve().relative_to(home.REPO_ROOT))
    except ValueError:
        tags["mlflow.source.name"] = str(path)
    state = git_state()
    if state is not None:
        tags["mlflow.source.git.commit"] = state[0]
        tags["mrdiff.git_dirty"] = str(state[1]).lower()
    command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else ""
    tags["mrdiff.entry_point"] = command[:500]
    return tags


def _proc_stat(pid: int) -> tuple[str, str] | None:
    """(state, start time in clock ticks) of a Linux process, None if /proc lacks it."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # the name may hold spaces and parens
    return fields[0], fields[19]


def owner_tags() -> dict[str, str]:
    """Who runs this process: host, pid, the pid's start time (pid reuse) and the home."""
    stat = _proc_stat(os.getpid())
    return {
        HOST_TAG: socket.gethostname(),
        PID_TAG: str(os.getpid()),
        PID_START_TAG: stat[1] if stat else "",
        HOME_TAG: str(home.mrdiff_home()),
    }


def process_gone(pid: int, start: str) -> str | None:
    """Why process ``pid`` (started at ``start`` ticks) no longer runs, or None if it does."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return f"process {pid} no longer exists"
    except PermissionError:
        pass  # it exists, owned by another user: /proc below says whether it has exited
    stat = _proc_stat(pid)
    if stat is None:
        return None  # no /proc: trust kill(0)
    if stat[0] in ("Z", "X"):
        return f"process {pid} has exited (state {stat[0]})"
    if start and stat[1] != start:
        return f"process {pid} exited and its pid was reused"
    return None


def reap_dead_runs(client: MlflowClient, experiment_id: str) -> list[str]:
    """Mark RUNNING runs of this host and home whose process is gone as KILLED; their ids.

    A process killed outright never closes its run; without this it stays RUNNING.
    """
    me = owner_tags()
    host = me[HOST_TAG].replace("'", "")
    query = f"attributes.status = 'RUNNING' and tags.`{HOST_TAG}` = '{host}'"
    killed = []
    for run in client.search_runs([experiment_id], filter_string=query, max_results=1000):
        tags = run.data.tags
        if tags.get(HOME_TAG) != me[HOME_TAG] or not tags.get(PID_TAG, "").isdigit():
            continue
        reason = process_gone(int(tags[PID_TAG]), tags.get(PID_START_TAG, ""))
        if reason is None:
            continue
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime())
        client.set_tag(
            run.info.run_id,
            KILLED_TAG,
            f"{reason} on {me[HOST_TAG]} (noticed {when} by pid {me[PID_TAG]}); the run was "
            "left RUNNING, so its process was killed before it could close it",
        )
        client.set_terminated(run.info.run_id, RunStatus.to_string(RunStatus.KILLED))
        killed.append(run.info.run_id)
    return killed
