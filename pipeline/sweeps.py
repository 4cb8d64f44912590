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

import dagster as dg

from pipeline.assets.sweep import LAMBDAS, UPSTREAM, lambda_sweep, lambda_sweep_summary
from pipeline.launch import materialize_command, run_partitions
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

defs = dg.Definitions(
    assets=[*UPSTREAM, lambda_sweep, lambda_sweep_summary],
    resources={"mlflow": MlflowTracking(), "io_manager": VersionedIOManager()},
    executor=dg.in_process_executor,
)

LOCATION = "pipeline.sweeps"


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
    status = run_partitions(
        "lambda_sweep",
        partitions,
        lambda lam: materialize_command(LOCATION, "lambda_sweep", args.config, lam),
        args.workers,
    )
    failed = sorted(p for p, code in status.items() if code != 0)
    if failed:
        print(f"lambda_sweep partitions {failed} failed; the summary is not rebuilt")
        return 1
    return subprocess.call(materialize_command(LOCATION, "lambda_sweep_summary", args.config))


if __name__ == "__main__":
    sys.exit(main())
