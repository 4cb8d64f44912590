"""Wall time of a 2-seed seed study with 1 dask worker and with 2, side by side.

The shared upstream (single_agent_policy, trajectories) is materialised once in a scratch
home and copied, so each worker count starts from the same state and computes the same two
seeds from nothing (no cache hit between them). Timed: from launching the seeds' runs to
the summary; the cluster's start-up is printed apart, and so are the cores the workers
actually got (their CPU seconds over the wall time): on a machine shared with other work a
second worker cannot take a core that is not free. Each worker is one process with one
torch thread.

Run: .venv/bin/python -m benchmarks.performance.seed_study_workers [-c configs/smoke.yaml]
     [--seeds 0,1]
"""

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import psutil

from benchmarks.common import argument_parser
from pipeline.launch import materialize_command
from pipeline.seed_cluster import SCHEDULER_ENV, SeedCluster
from pipeline.seed_runs import study


def use_home(path: Path) -> None:
    os.environ["MRDIFF_HOME"] = str(path)
    os.environ["DAGSTER_HOME"] = str(path / "dagster")
    os.environ["MLFLOW_TRACKING_URI"] = f"sqlite:///{path / 'mlflow.db'}"


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("-c", "--config", default="configs/smoke.yaml")
    parser.add_argument("--seeds", default="0,1")
    args = parser.parse_args()
    seeds = args.seeds.split(",")
    with tempfile.TemporaryDirectory(prefix="mrdiff-seed-bench-") as scratch:
        base = Path(scratch) / "upstream"
        (base / "dagster").mkdir(parents=True)
        (base / "dagster" / "dagster.yaml").touch()
        use_home(base)
        start = time.monotonic()
        subprocess.run(materialize_command("pipeline", "+trajectories", args.config), check=True)
        print(f"upstream (+trajectories): {time.monotonic() - start:.0f} s", flush=True)
        results = {}
        for workers in (1, 2):
            # SQLite and the MLflow database are plain files: a copy is a second home.
            work = Path(scratch) / f"workers{workers}"
            shutil.copytree(base, work)
            use_home(work)
            start = time.monotonic()
            with SeedCluster(workers) as cluster:
                started = time.monotonic() - start
                os.environ[SCHEDULER_ENV] = cluster.address
                processes = [psutil.Process(pid) for pid in cluster.worker_pids().values()]
                busy_before = sum(worker_cpu_seconds(p) for p in processes)
                load_before = os.getloadavg()[0]
                start = time.monotonic()
                code = study(seeds, args.config, upstream=False)
                seconds = time.monotonic() - start
                busy = sum(worker_cpu_seconds(p) for p in processes) - busy_before
                load = (load_before + os.getloadavg()[0]) / 2
                results[workers] = (seconds, started, busy / seconds, load, code)
    print(f"\n{len(seeds)}-seed study, profile {args.config}, {os.cpu_count()} cores")
    print("workers  study wall s  cores the workers got  load average  cluster start s  exit")
    for workers, (seconds, started, cores, load, code) in results.items():
        line = f"{workers:>7}  {seconds:12.0f}  {cores:21.2f}  {load:12.1f}"
        print(f"{line}  {started:15.1f}  {code:>4}")
    one, two = results[1][0], results[2][0]
    print(f"speed-up with 2 workers: {one / two:.2f}x")


def worker_cpu_seconds(process: psutil.Process) -> float:
    """CPU seconds of a worker so far: how much of the machine it got, beside other work."""
    times = process.cpu_times()
    return times.user + times.system


if __name__ == "__main__":
    main()
