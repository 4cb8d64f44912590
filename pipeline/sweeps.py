"""The sweeps code location (`-m pipeline.sweeps`) and its driver.

Partitioned assets cannot join `--select '*'` of the main location (the CLI wants one
partition per run), so sweeps live here, reading the main location's assets from the same
instance and store. `python -m pipeline.sweeps` materialises every lambda partition as its
own Dagster run, `--workers` at a time, in parallel processes (what a UI backfill does),
then the summary.
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg

from pipeline.assets.sweep import LAMBDAS, UPSTREAM, lambda_sweep, lambda_sweep_summary
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

defs = dg.Definitions(
    assets=[*UPSTREAM, lambda_sweep, lambda_sweep_summary],
    resources={"mlflow": MlflowTracking(), "io_manager": VersionedIOManager()},
    executor=dg.in_process_executor,
)

DAGSTER = str(Path(sys.executable).with_name("dagster"))


def materialize_command(select: str, config: str | None, partition: str | None) -> list[str]:
    command = [DAGSTER, "asset", "materialize", "-m", "pipeline.sweeps", "--select", select]
    if partition is not None:
        command += ["--partition", partition]
    return command + (["-c", config] if config else [])


def run_partitions(partitions: list[str], config: str | None, workers: int) -> dict[str, int]:
    """Each partition as its own `dagster asset materialize` process, `workers` at a time;
    returns partition -> exit status. Each process's output goes to this one's."""
    running: dict[str, subprocess.Popen] = {}
    pending, status = list(partitions), {}
    while pending or running:
        while pending and len(running) < workers:
            partition = pending.pop(0)
            print(f"lambda_sweep[{partition}]: started", flush=True)
            running[partition] = subprocess.Popen(
                materialize_command("lambda_sweep", config, partition), env=os.environ
            )
        for partition, process in list(running.items()):
            if process.poll() is not None:
                status[partition] = process.returncode
                print(f"lambda_sweep[{partition}]: exit {process.returncode}", flush=True)
                del running[partition]
        time.sleep(0.5)
    return status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-c", "--config", help="run-config YAML (e.g. configs/sweep.yaml)")
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="partitions run at once (default: one per core; each run uses lambda_sweep's "
        "torch_threads, 1 unless configured)",
    )
    parser.add_argument(
        "--partitions",
        default=",".join(LAMBDAS.get_partition_keys()),
        help="comma-separated lambdas, of the partitions " + ",".join(LAMBDAS.get_partition_keys()),
    )
    args = parser.parse_args(argv)
    partitions = [p.strip() for p in args.partitions.split(",") if p.strip()]
    unknown = sorted(set(partitions) - set(LAMBDAS.get_partition_keys()))
    if unknown or args.workers < 1:
        parser.error(
            f"--partitions {unknown} not among {LAMBDAS.get_partition_keys()}"
            if unknown
            else f"--workers must be >= 1, got {args.workers}"
        )
    status = run_partitions(partitions, args.config, args.workers)
    failed = sorted(p for p, code in status.items() if code != 0)
    if failed:
        print(f"lambda_sweep partitions {failed} failed; the summary is not rebuilt")
        return 1
    return subprocess.call(materialize_command("lambda_sweep_summary", args.config, None))


if __name__ == "__main__":
    sys.exit(main())
