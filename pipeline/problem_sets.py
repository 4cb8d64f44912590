"""The problem sets' code location (`-m pipeline.problem_sets`) and its driver.

`python -m pipeline.problem_sets --split validation` materialises problem_plans then
problem_table for every set of the split, one Dagster run per set, `--workers` at a time,
reading the main location's diffusion_checkpoint from the same instance and store.
"""

import argparse
import sys

import dagster as dg

from pipeline.assets.problems import PROBLEM_SETS, SPLITS, UPSTREAM, problem_plans, problem_table
from pipeline.launch import materialize_command, run_partitions
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

defs = dg.Definitions(
    assets=[*UPSTREAM, problem_plans, problem_table],
    resources={"mlflow": MlflowTracking(), "io_manager": VersionedIOManager()},
    executor=dg.in_process_executor,
)

LOCATION = "pipeline.problem_sets"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="validation", choices=sorted(SPLITS))
    parser.add_argument("--sets", help="comma-separated set names (random8, ...); default all")
    parser.add_argument("-c", "--config", help="run-config YAML (e.g. problem_plans' count)")
    parser.add_argument("--workers", type=int, default=1, help="sets planned at once")
    args = parser.parse_args(argv)
    keys = [k for k in PROBLEM_SETS.get_partition_keys() if k.startswith(f"{args.split}.")]
    if args.sets:
        wanted = {f"{args.split}.{name.strip()}" for name in args.sets.split(",")}
        unknown = sorted(wanted - set(keys))
        if unknown:
            parser.error(f"--sets {unknown} not among {keys}")
        keys = [k for k in keys if k in wanted]
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    status = run_partitions(
        "problem_sets",
        keys,
        lambda key: materialize_command(LOCATION, "problem_plans,problem_table", args.config, key),
        args.workers,
    )
    failed = sorted(k for k, code in status.items() if code != 0)
    if failed:
        print(f"problem sets {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
