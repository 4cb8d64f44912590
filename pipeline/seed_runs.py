"""The seed-study code location (`-m pipeline.seed_runs`) and its driver.

The seed study's partitions retrain models, so they live in their own location, like the
lambda sweep: `make run`'s `--select '*'` of the main location never reaches them. Its steps
run on a dask.distributed cluster (pipeline/seed_cluster.py); the instance, the store and
MLflow are the main location's.

`python -m pipeline.seed_runs --seeds 0,1 -c configs/smoke.yaml` takes the profile's
settings of diffusion_checkpoint, mappo_critic and guided_plans, materialises the shared
upstream (`+trajectories`, a cache hit when it is there), registers the seeds as partitions,
starts a local cluster of `--workers` single-threaded workers (or uses `--scheduler`),
launches one Dagster run per seed at once, then the summary. From the UI: add partitions to
`training_seed` and launch a backfill of the `seed_study` group with $MRDIFF_DASK_SCHEDULER
set for the webserver (the run config of `--print-config` in the launchpad).
"""

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import dagster as dg
import yaml

from pipeline.assets.planning import GuidedPlansConfig
from pipeline.assets.seed_study import (
    PREFIX,
    SEED_ASSETS,
    SEEDS,
    UPSTREAM,
    seed_study_summary,
)
from pipeline.launch import materialize_command, run_partitions
from pipeline.seed_cluster import SCHEDULER_ENV, SeedCluster, seed_study_executor
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

defs = dg.Definitions(
    assets=[*UPSTREAM, *SEED_ASSETS, seed_study_summary],
    resources={"mlflow": MlflowTracking(), "io_manager": VersionedIOManager()},
    executor=seed_study_executor,
)

# Profile ops the seed study takes over: its stages under the seed_study/ prefix.
PROFILE_OPS = ("diffusion_checkpoint", "mappo_critic", "guided_plans")
LOCATION = "pipeline.seed_runs"
PARTITIONED = ",".join(a.key.to_user_string() for a in SEED_ASSETS)


def study_run_config(profile: dict, plans: int | None = None) -> dict:
    """The seed study's run config from a profile's (configs/smoke.yaml): the profile's
    settings of each retrained stage, under the op name of its seed-study copy. With
    `plans`, every method plans that many joint plans per scenario and seed (the paired
    repeats at most that many): a seed's planning then costs a fraction of the profile's."""
    ops = profile.get("ops", {})
    run = {f"{PREFIX}__{op}": ops[op] for op in PROFILE_OPS if op in ops}
    if plans is not None:
        planning = dict(run.get(f"{PREFIX}__guided_plans", {}).get("config", {}))
        planning["success_repeats"] = plans
        default = GuidedPlansConfig.model_fields["repeats"].default  # when the profile omits it
        planning["repeats"] = min(planning.get("repeats", default), plans)
        run[f"{PREFIX}__guided_plans"] = {"config": planning}
    return {"ops": run}


def study(
    seeds: list[str], profile_path: str, *, upstream: bool = True, plans: int | None = None
) -> int:
    """Materialise the seeds' partitions and the summary; the cluster is $MRDIFF_DASK_SCHEDULER."""
    profile = yaml.safe_load(Path(profile_path).read_text()) or {}
    with tempfile.TemporaryDirectory(prefix="mrdiff-seed-study-") as tmp:
        config = Path(tmp) / "seed_study.yaml"
        config.write_text(yaml.safe_dump(study_run_config(profile, plans), sort_keys=False))
        if upstream:  # the main location's trajectories, with the profile's settings
            print("upstream: +trajectories of the main location", flush=True)
            shared = materialize_command("pipeline", "+trajectories", profile_path)
            if subprocess.call(shared, env=os.environ) != 0:
                print("the upstream trajectories failed; no seed was run")
                return 1
        with dg.DagsterInstance.get() as instance:
            instance.add_dynamic_partitions(SEEDS.name, seeds)
        # Every seed at once: their steps queue on the cluster.
        status = run_partitions(
            "seed_study",
            seeds,
            lambda seed: materialize_command(LOCATION, PARTITIONED, str(config), seed),
            workers=len(seeds),
        )
        failed = sorted(seed for seed, code in status.items() if code != 0)
        if failed:
            print(f"seed_study seeds {failed} failed; the summary is not rebuilt")
            return 1
        summary = materialize_command(LOCATION, f"{PREFIX}/summary", str(config))
        return subprocess.call(summary, env=os.environ)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", required=True, help="comma-separated training seeds: 0,1,2")
    parser.add_argument("-c", "--config", required=True, help="profile (configs/smoke.yaml)")
    parser.add_argument(
        "--scheduler",
        default=os.environ.get(SCHEDULER_ENV),
        help=f"a running dask scheduler (default ${SCHEDULER_ENV}); none: start a local one",
    )
    parser.add_argument(
        "--workers", type=int, default=2, help="local workers when no scheduler (default 2)"
    )
    parser.add_argument(
        "--plans",
        type=int,
        help="joint plans of every method per scenario and seed (default: the profile's "
        "repeats and success_repeats)",
    )
    parser.add_argument(
        "--no-upstream",
        action="store_true",
        help="do not materialise the main location's +trajectories first",
    )
    parser.add_argument(
        "--print-config", action="store_true", help="print the study's run config and exit"
    )
    args = parser.parse_args(argv)
    seeds = [s.strip() for s in args.seeds.split(",") if s.strip()]
    bad = [s for s in seeds if not s.isdigit()]
    if bad or not seeds or args.workers < 1:
        parser.error(f"--seeds takes integers >= 0, got {bad or args.seeds!r}; --workers >= 1")
    if args.plans is not None and args.plans < 1:
        parser.error(f"--plans takes an integer >= 1 (joint plans per method), got {args.plans}")
    if args.print_config:
        profile = yaml.safe_load(Path(args.config).read_text()) or {}
        print(yaml.safe_dump(study_run_config(profile, args.plans), sort_keys=False), end="")
        return 0
    with contextlib.ExitStack() as stack:
        if not args.scheduler:
            start = time.monotonic()
            cluster = stack.enter_context(SeedCluster(args.workers, echo=True))
            print(
                f"dask cluster {cluster.address}: {args.workers} workers, 1 thread each "
                f"(started in {time.monotonic() - start:.1f} s)",
                flush=True,
            )
            args.scheduler = cluster.address
        os.environ[SCHEDULER_ENV] = args.scheduler
        return study(seeds, args.config, upstream=not args.no_upstream, plans=args.plans)


if __name__ == "__main__":
    sys.exit(main())
