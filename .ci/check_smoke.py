"""After two identical smoke materialisations: each asset has a computing MLflow run and a
cache-hit run carrying the run tags (docs/architecture.md, "MLflow runs"), and the hit took
under 10 % of the compute.

Usage: python .ci/check_smoke.py ASSET [ASSET ...]   (reads MRDIFF_HOME's MLflow store)
"""

import sys

from mlflow import MlflowClient

from pipeline.home import mlflow_tracking_uri

TAGS = ("dagster.run_id", "dagster.asset_key", "dagster.code_version", "mrdiff.cache_key")


def main(assets: list[str]) -> int:
    client = MlflowClient(tracking_uri=mlflow_tracking_uri())
    experiment = client.get_experiment_by_name("mrdiff")
    failures = []
    for asset in assets:
        runs = client.search_runs(
            [experiment.experiment_id],
            f"attributes.run_name = '{asset}'",
            order_by=["attributes.start_time ASC"],
        )
        hits = [r.data.tags.get("mrdiff.cache_hit") for r in runs]
        if hits != ["false", "true"]:
            failures.append(f"{asset}: expected a compute run then a cache hit, got {hits}")
            continue
        compute, hit = (r.info.end_time - r.info.start_time for r in runs)
        missing = [t for r in runs for t in TAGS if t not in r.data.tags]
        if missing:
            failures.append(f"{asset}: runs lack tags {sorted(set(missing))}")
        print(
            f"{asset}: compute {compute / 1000:.2f} s, cache hit {hit / 1000:.2f} s "
            f"({100 * hit / compute:.1f} %)"
        )
        if hit >= 0.1 * compute:
            failures.append(f"{asset}: the cache hit took {hit} ms, not under 10 % of {compute}")
    for line in failures:
        print("FAIL", line)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
