"""Where the UIs open: the pages `make ui` prints once both servers answer.

``python -m pipeline.ui [--wait SECONDS]`` prints the Dagster asset graph and the MLflow
runs table of experiment ``mrdiff`` (created, with its model-training tag, if missing).
"""

import argparse
import sys
import time
import urllib.error
import urllib.request

from pipeline.tracking import MlflowTracking

DAGSTER_URL = "http://127.0.0.1:3000"


def landing_pages(dagster_url: str = DAGSTER_URL, mlflow_url: str | None = None) -> dict[str, str]:
    """{page: URL} of the Dagster asset graph and the MLflow runs table of ``mrdiff``."""
    tracking = MlflowTracking(ui_url=mlflow_url)
    _, experiment_id = tracking.connect()
    return {
        "Dagster asset graph": f"{dagster_url.rstrip('/')}/asset-groups",
        f"MLflow runs of {tracking.experiment!r}": tracking.runs_url(experiment_id),
    }


def _answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=5):
            return True
    except (urllib.error.URLError, OSError):
        return False


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dagster-url", default=DAGSTER_URL)
    parser.add_argument("--mlflow-url", default=None, help="default: from the tracking URI")
    parser.add_argument(
        "--wait", type=float, default=0, help="seconds to wait for both UIs to answer first"
    )
    args = parser.parse_args(argv)
    # Wait first: on a fresh home the MLflow server creates the database, not both at once.
    bases = {args.dagster_url, MlflowTracking(ui_url=args.mlflow_url).runs_url("0").split("#")[0]}
    deadline = time.monotonic() + args.wait
    pending = bases if args.wait > 0 else set()
    while pending and time.monotonic() < deadline:
        pending = {url for url in pending if not _answers(url)}
        if pending:
            time.sleep(1)
    pages = landing_pages(args.dagster_url, args.mlflow_url)
    width = max(map(len, pages))
    lines = [f"{name:<{width}}  {url}" for name, url in pages.items()]
    if pending:
        lines.append(f"(not answering yet after {args.wait:.0f} s: {', '.join(sorted(pending))})")
    print("\n".join(["", *lines, ""]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
