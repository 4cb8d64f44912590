"""The Dagster and MLflow UIs on a real pipeline run, no mocks.

One dagster-webserver on the `-m pipeline` code location and one MLflow server share an
isolated mrdiff home. The tiny profile is materialised once, launched through the GraphQL
API behind the UI's "Materialize" button; the browser tests then look at what it left.
"""

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from contracts import ASSETS, LINEAGE
from tiny_profile import TINY_PIPELINE_OPS
from ui_servers import (
    CHROMIUM,
    CHROMIUM_ARGS,
    TERMINAL_RUN_STATUSES,
    GraphQL,
    artifacts_dir,
    server_env,
    start_dagster_webserver,
    start_mlflow_server,
)

pytestmark = pytest.mark.slow

# The tiny policy is untrained; the held-out check is lifted like the others (tiny_profile
# wins if it lifts it itself).
RUN_CONFIG = {
    "ops": {"single_agent_policy_held_out_success": {"config": {"min_success": 0.0}}}
    | TINY_PIPELINE_OPS
}
RUN_TIMEOUT_S = 300
SERVER_START_S = 180  # both servers take 10-25 s on an idle 2-core machine

WORKSPACE = """{ workspaceOrError { __typename
  ... on Workspace { locationEntries { name loadStatus locationOrLoadError { __typename
    ... on RepositoryLocation { repositories { name } }
    ... on PythonError { message stack } } } }
  ... on PythonError { message } } }"""
ASSET_GRAPH = "{ assetNodes { assetKey { path } dependencyKeys { path } } }"
LAUNCH = """mutation($params: ExecutionParams!) { launchRun(executionParams: $params) {
  __typename
  ... on LaunchRunSuccess { run { runId } }
  ... on RunConfigValidationInvalid { errors { message } }
  ... on PythonError { message stack }
  ... on Error { message } } }"""
RUN_STATUS = "query($id: ID!) { runOrError(runId: $id) { __typename ... on Run { status } } }"
RUN_ERRORS = """query($id: ID!) { logsForRun(runId: $id, limit: 10000) {
  ... on EventConnection { events { __typename
    ... on MessageEvent { message level stepKey }
    ... on ErrorEvent { error { message } } } } } }"""
LATEST_MATERIALISATIONS = """query($keys: [AssetKeyInput!]) { assetNodes(assetKeys: $keys) {
  assetKey { path } assetMaterializations(limit: 1) { runId } } }"""


@pytest.fixture(scope="module")
def ui_home(tmp_path_factory) -> Path:
    """The isolated mrdiff home both servers and the run work in."""
    return tmp_path_factory.mktemp("ui-home")


@pytest.fixture(scope="module")
def dagster_process(ui_home):
    """dagster-webserver, started without waiting; killed with its run workers."""
    server = start_dagster_webserver(ui_home, ui_home / "dagster-webserver.log")
    yield server
    server.stop()


@pytest.fixture(scope="module")
def mlflow_db(ui_home, _mlflow_template_db) -> Path:
    """The MLflow store with its tables already made, so the MLflow server and the run's
    first contact never migrate the same file at once."""
    db = ui_home / "mlflow.db"
    shutil.copy(_mlflow_template_db, db)
    return db


@pytest.fixture(scope="module")
def dagster_ui(dagster_process, mlflow_db):
    """The webserver once it answers with the code location loaded, and its GraphQL.

    Fixtures set up in argument order: the MLflow store is made while the webserver
    imports the pipeline."""
    dagster_process.wait_until_answers("/server_info", SERVER_START_S)
    gql = GraphQL(dagster_process.url)
    deadline = time.monotonic() + SERVER_START_S
    while any(e["loadStatus"] == "LOADING" for e in _location_entries(gql)):
        if time.monotonic() > deadline:
            raise RuntimeError(f"code location still loading; log:\n{dagster_process.tail()}")
        time.sleep(0.5)
    return dagster_process, gql


@pytest.fixture(scope="module")
def mlflow_server(ui_home, mlflow_db):
    """The MLflow server, started without waiting: its start-up overlaps the run."""
    server = start_mlflow_server(ui_home, ui_home / "mlflow-server.log")
    yield server
    server.stop()


@pytest.fixture(scope="module")
def mlflow_ui(mlflow_server):
    mlflow_server.wait_until_answers("/health", SERVER_START_S)
    return mlflow_server


@pytest.fixture(scope="module")
def launched_run(dagster_ui, mlflow_server) -> dict:
    """Every asset of the contract and everything upstream of it, launched through GraphQL
    on the tiny profile and polled to its end: {run_id, status, selection, errors}."""
    server, gql = dagster_ui
    deps = _dependencies(gql)
    selection = sorted(set().union(*(_upstream_closure(deps, key) for key in ASSETS)))
    params = {
        "selector": {
            "repositoryLocationName": "pipeline",
            "repositoryName": "__repository__",
            "jobName": "__ASSET_JOB",
            "assetSelection": [{"path": [key]} for key in selection],
        },
        "runConfigData": RUN_CONFIG,
    }
    launched = gql(LAUNCH, params=params)["launchRun"]
    if launched["__typename"] != "LaunchRunSuccess":
        pytest.fail(f"launchRun refused: {launched}\nwebserver log:\n{server.tail()}")
    run_id = launched["run"]["runId"]
    deadline = time.monotonic() + RUN_TIMEOUT_S
    status = None
    while time.monotonic() < deadline:
        status = gql(RUN_STATUS, id=run_id)["runOrError"].get("status")
        if status in TERMINAL_RUN_STATUSES:
            break
        time.sleep(1)
    errors = [] if status == "SUCCESS" else _run_errors(gql, run_id)
    return {"run_id": run_id, "status": status, "selection": selection, "errors": errors}


@pytest.fixture(scope="module")
def printed_pages(ui_home, dagster_ui, mlflow_ui) -> dict[str, str]:
    """What `make ui` prints once both servers answer: {page: URL}."""
    server, _ = dagster_ui
    out = subprocess.run(
        [sys.executable, "-m", "pipeline.ui", "--wait", "60"]
        + ["--dagster-url", server.url, "--mlflow-url", mlflow_ui.url],
        env=server_env(ui_home),
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    pages = dict(line.split("  ", 1) for line in out.strip().splitlines())
    return {name.strip(): url.strip() for name, url in pages.items()}


@pytest.fixture(scope="module")
def browser():
    """Debian's headless Chromium under Playwright (never a downloaded browser)."""
    if not Path(CHROMIUM).exists():
        reason = f"{CHROMIUM} is missing (apt-get install chromium)"
        if os.environ.get("CI"):
            pytest.fail(f"{reason}; the browser tests must run in CI", pytrace=False)
        pytest.skip(reason)
    from playwright.sync_api import expect, sync_playwright

    # The pages load while the other test worker trains: 5 s (Playwright's default) is short.
    expect.set_options(timeout=60_000)
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(
            executable_path=CHROMIUM, args=CHROMIUM_ARGS, timeout=60_000
        )
        yield chromium
        chromium.close()


def _location_entries(gql) -> list[dict]:
    workspace = gql(WORKSPACE)["workspaceOrError"]
    assert workspace["__typename"] == "Workspace", workspace
    return workspace["locationEntries"]


def _dependencies(gql) -> dict[str, set[str]]:
    """asset key -> the keys it depends on, as the webserver reports them."""
    nodes = gql(ASSET_GRAPH)["assetNodes"]
    return {
        "/".join(n["assetKey"]["path"]): {"/".join(d["path"]) for d in n["dependencyKeys"]}
        for n in nodes
    }


def _upstream_closure(deps: dict[str, set[str]], key: str) -> set[str]:
    seen, todo = set(), [key]
    while todo:
        node = todo.pop()
        if node not in seen:
            seen.add(node)
            todo.extend(deps.get(node, ()))
    return seen


def _run_errors(gql, run_id: str) -> list[str]:
    """The run's ERROR-level events and step failures, one line each."""
    events = gql(RUN_ERRORS, id=run_id)["logsForRun"].get("events", [])
    lines = []
    for event in events:
        if event.get("level") in ("ERROR", "CRITICAL") or event.get("error"):
            error = (event.get("error") or {}).get("message", "")
            step = event.get("stepKey") or "run"
            lines.append(f"{event['__typename']} [{step}] {event['message']} {error}")
    return lines


def _new_page(browser, width: int, height: int):
    """A page that can reach only 127.0.0.1: nothing else answers on this network, and a
    request left hanging would stall the page's load."""
    context = browser.new_context(viewport={"width": width, "height": height})
    context.route(re.compile(r"^(?!http://127\.0\.0\.1[:/])"), lambda route: route.abort())
    # Dagster's first visit opens a "Join the community" dialog over the graph.
    context.add_init_script("localStorage.setItem('communityNux', '\"1\"')")
    context.set_default_timeout(60_000)
    return context.new_page()


def test_code_location_loads_the_six_assets_with_their_lineage(dagster_ui):
    _, gql = dagster_ui
    (entry,) = [e for e in _location_entries(gql) if e["name"] == "pipeline"]
    location = entry["locationOrLoadError"]
    assert location["__typename"] == "RepositoryLocation", location
    assert [r["name"] for r in location["repositories"]] == ["__repository__"]
    deps = _dependencies(gql)
    assert set(ASSETS) <= set(deps), f"missing: {set(ASSETS) - set(deps)}"
    # Exactly the designed edges among the six (other assets may depend on them).
    assert {key: deps[key] & set(ASSETS) for key in ASSETS} == LINEAGE


def test_graphql_launched_run_materialises_every_asset(dagster_ui, launched_run):
    _, gql = dagster_ui
    run_id = launched_run["run_id"]
    assert launched_run["status"] == "SUCCESS", (
        f"run {run_id} ended {launched_run['status']}:\n" + "\n".join(launched_run["errors"])
    )
    assert set(ASSETS) <= set(launched_run["selection"])
    nodes = gql(LATEST_MATERIALISATIONS, keys=[{"path": [key]} for key in ASSETS])["assetNodes"]
    latest = {
        n["assetKey"]["path"][0]: [m["runId"] for m in n["assetMaterializations"]] for n in nodes
    }
    assert latest == {key: [run_id] for key in ASSETS}


def test_dagster_asset_graph_shows_the_six_materialised_assets(browser, dagster_ui, launched_run):
    assert launched_run["status"] == "SUCCESS", "the shared run failed; see the GraphQL test"
    from playwright.sync_api import expect

    server, _ = dagster_ui
    # Wide enough for full asset nodes: a narrower graph zooms out to minimal nodes whose
    # names are middle-truncated ("single_age…_policy").
    page = _new_page(browser, 2400, 1100)
    try:
        page.goto(server.url + "/asset-groups")
        expect(page.get_by_text("Global asset lineage")).to_be_visible()
        expect(page.get_by_text("planning", exact=True).first).to_be_visible()
        if not page.get_by_text("metric_table", exact=True).is_visible():
            page.keyboard.press("Alt+KeyE")  # the graph's "expand all groups" shortcut
        for key in ASSETS:
            expect(page.get_by_text(key, exact=True)).to_be_visible()
        # Each node's status row reports the shared run's materialisation; the statuses load
        # after the graph, node by node (seconds each on a busy 2-core machine).
        materialised = page.get_by_text("Materialized", exact=True)
        expect(materialised.nth(len(ASSETS) - 1)).to_be_visible(timeout=60_000)
    finally:
        page.screenshot(path=artifacts_dir() / "dagster-asset-graph.png", full_page=True)
        page.context.close()


def test_make_ui_prints_the_asset_graph_and_the_runs_table(printed_pages, dagster_ui, mlflow_ui):
    import requests

    experiment = requests.get(
        mlflow_ui.url + "/api/2.0/mlflow/experiments/get-by-name",
        params={"experiment_name": "mrdiff"},
        timeout=30,
    ).json()["experiment"]
    runs_table = f"{mlflow_ui.url}/#/experiments/{experiment['experiment_id']}/runs"
    assert printed_pages == {
        "Dagster asset graph": dagster_ui[0].url + "/asset-groups",
        "MLflow runs of 'mrdiff'": runs_table,
    }
    tags = {t["key"]: t["value"] for t in experiment["tags"]}
    assert tags["mlflow.experimentKind"] == "custom_model_development"


def test_mlflow_experiment_page_lists_one_run_per_asset(
    browser, printed_pages, mlflow_ui, launched_run
):
    assert launched_run["status"] == "SUCCESS", "the shared run failed; see the GraphQL test"
    from playwright.sync_api import expect

    selection = launched_run["selection"]
    page = _new_page(browser, 2000, 1000)
    try:
        # The printed URL as it is: the experiment's kind tag opens the training runs table
        # (without it MLflow 3 shows its GenAI overview).
        page.goto(printed_pages["MLflow runs of 'mrdiff'"])
        for key in selection:  # every materialisation opened one MLflow run named after it
            expect(page.get_by_role("link", name=key, exact=True)).to_be_visible()
        expect(page.get_by_text(f"{len(selection)} matching runs")).to_be_visible()
        # The Dataset column names each run's inputs, "name (digest)", e.g. trajectories on
        # the diffusion run: the first input, then "+1" for each further one.
        expect(page.get_by_role("columnheader", name="Dataset").first).to_be_visible()
        for key in selection:
            # The grid pins the run name in a row of its own; its other cells share the index.
            named = page.get_by_role("row").filter(
                has=page.get_by_role("link", name=key, exact=True)
            )
            index = named.first.get_attribute("aria-rowindex")
            row = page.locator(f'[role="row"][aria-rowindex="{index}"]')
            upstream = sorted(LINEAGE[key])
            if not upstream:
                continue
            expect(row.get_by_text(re.compile(rf"^{upstream[0]} \([0-9a-f]{{8}}"))).to_be_visible()
            if len(upstream) > 1:
                expect(row.get_by_text(f"+{len(upstream) - 1}", exact=True)).to_be_visible()
    finally:
        page.screenshot(path=artifacts_dir() / "mlflow-experiment-runs.png", full_page=True)
        page.context.close()
