"""A materialisation killed outright (SIGKILL) leaves its MLflow run RUNNING; the next
materialisation of the same home marks it KILLED and says why (pipeline/lineage.py)."""

import os
import signal
import subprocess
import sys

import dagster as dg
from mlflow import MlflowClient

from pipeline import home
from pipeline.lineage import KILLED_TAG
from pipeline.stage import StageResult, materialize
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

# A stage stuck in its compute: its run is open and RUNNING until the process ends.
HOLD_A_RUN = """
import time
from pipeline.tracking import MlflowTracking
with MlflowTracking().open_run(asset_key="victim", tags={}, params={}) as run:
    print(run.run_id, flush=True)
    time.sleep(300)
"""


@dg.asset(code_version="1")
def later(context: dg.AssetExecutionContext, tracking: MlflowTracking) -> dg.Output:
    return materialize(context, tracking, config={}, compute=lambda log: StageResult({"n": 1}))


def _run_id(child: subprocess.Popen) -> str:
    run_id = child.stdout.readline().strip()
    assert len(run_id) == 32, f"the child opened no run (exit {child.poll()})"
    return run_id


def test_a_killed_materialisation_is_marked_killed_by_the_next(instance, tmp_path):
    env = dict(os.environ)
    other_home = {**env, "MRDIFF_HOME": str(tmp_path / "another-home")}  # same MLflow store
    children = [  # started together: each takes seconds to import
        subprocess.Popen(
            [sys.executable, "-c", HOLD_A_RUN], env=e, stdout=subprocess.PIPE, text=True
        )
        for e in (env, env, other_home)
    ]
    try:
        victim, survivor, stranger = children
        victim_run, survivor_run, stranger_run = (_run_id(child) for child in children)
        client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
        tags = client.get_run(victim_run).data.tags
        assert tags["mrdiff.pid"] == str(victim.pid)
        assert tags["mrdiff.home"] == str(home.mrdiff_home())
        for child in (victim, stranger):
            os.kill(child.pid, signal.SIGKILL)
            child.wait(timeout=30)
        assert client.get_run(victim_run).info.status == "RUNNING"  # nobody closed it

        result = dg.materialize(
            [later],
            instance=instance,
            resources={"io_manager": VersionedIOManager(), "tracking": MlflowTracking()},
        )

        dead = client.get_run(victim_run)
        assert dead.info.status == "KILLED"
        assert dead.info.end_time is not None
        reason = dead.data.tags[KILLED_TAG]
        assert f"process {victim.pid} no longer exists" in reason
        assert "killed before it could close it" in reason
        # A live process's run and another home's run are not this materialisation's to close.
        assert client.get_run(survivor_run).info.status == "RUNNING"
        assert client.get_run(stranger_run).info.status == "RUNNING"
        assert KILLED_TAG not in client.get_run(survivor_run).data.tags
        messages = [e.user_message for e in instance.all_logs(result.run_id)]
        assert any(victim_run in m and "marked KILLED" in m for m in messages)
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
                child.wait(timeout=30)
