"""Real servers for the UI tests: dagster-webserver and the MLflow UI in their own process
groups, a GraphQL client and a headless Chromium, all with timeouts and stderr tails."""

import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import requests

REPO = Path(__file__).resolve().parent.parent
VENV_BIN = REPO / ".venv" / "bin"
CHROMIUM = "/usr/bin/chromium"
# Headless and quiet: without the background-networking flags Chromium keeps calling home,
# which floods a closed network.
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TERMINAL_RUN_STATUSES = {"SUCCESS", "FAILURE", "CANCELED"}

# An empty dagster.yaml gives the QueuedRunCoordinator, whose queue only `dagster-daemon`
# drains (`dagster dev` starts one, dagster-webserver does not): a launched run would stay
# QUEUED. The default coordinator hands it straight to the default run launcher.
DAGSTER_YAML = """\
run_coordinator:
  module: dagster.core.run_coordinator
  class: DefaultRunCoordinator
telemetry:
  enabled: false
"""


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (the server binds it a moment later)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def server_env(home: Path) -> dict[str, str]:
    """The environment of both servers: everything under the isolated mrdiff home."""
    return {
        **os.environ,
        "MRDIFF_HOME": str(home),
        "DAGSTER_HOME": str(home / "dagster"),
        "MLFLOW_TRACKING_URI": f"sqlite:///{home / 'mlflow.db'}",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "DO_NOT_TRACK": "true",
        # The job runner (8 huey consumers) only serves GenAI scorers; it costs seconds.
        "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false",
        "PYTHONUNBUFFERED": "1",
    }


@dataclass
class Server:
    """A server process, leader of its own process group, logging to one file."""

    name: str
    url: str
    proc: subprocess.Popen
    log: Path

    @classmethod
    def start(cls, name: str, cmd: list[str], env: dict[str, str], log: Path, port: int):
        with open(log, "wb") as out:
            proc = subprocess.Popen(
                cmd,
                cwd=REPO,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # its children (code server, run workers) follow it
            )
        return cls(name, f"http://127.0.0.1:{port}", proc, log)

    def tail(self, lines: int = 40) -> str:
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        return "\n".join(text.splitlines()[-lines:])

    def wait_until_answers(self, path: str, timeout: float) -> None:
        """Poll GET url+path until 200; raise with the log tail if it dies or times out."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"{self.name} exited with {self.proc.returncode} before answering;"
                    f" log tail:\n{self.tail()}"
                )
            try:
                if requests.get(self.url + path, timeout=5).status_code == 200:
                    return
            except requests.RequestException:
                pass
            time.sleep(0.5)
        raise RuntimeError(
            f"{self.name} did not answer {self.url}{path} in {timeout:.0f} s;"
            f" log tail:\n{self.tail()}"
        )

    def stop(self, grace: float = 5.0) -> None:
        """SIGTERM the whole process group, then SIGKILL whatever is left of it."""
        pgid = self.proc.pid  # start_new_session: the leader's pid is the group id
        for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 5.0)):
            try:
                os.killpg(pgid, sig)
            except ProcessLookupError:
                return
            try:
                self.proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                pass


def start_dagster_webserver(home: Path, log: Path) -> Server:
    """dagster-webserver on the `-m pipeline` code location; instance in home/dagster."""
    (home / "dagster").mkdir(parents=True, exist_ok=True)
    (home / "dagster" / "dagster.yaml").write_text(DAGSTER_YAML)
    port = free_port()
    cmd = [str(VENV_BIN / "dagster-webserver"), "-h", "127.0.0.1", "-p", str(port)]
    return Server.start("dagster-webserver", [*cmd, "-m", "pipeline"], server_env(home), log, port)


def start_mlflow_server(home: Path, log: Path) -> Server:
    """The MLflow UI on the same sqlite store the pipeline logs into."""
    port = free_port()
    cmd = [
        str(VENV_BIN / "mlflow"),
        "server",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        "--workers",
        "1",
        "--backend-store-uri",
        f"sqlite:///{home / 'mlflow.db'}",
        "--default-artifact-root",
        (home / "mlartifacts").as_uri(),
    ]
    return Server.start("mlflow server", cmd, server_env(home), log, port)


class GraphQL:
    """POST queries to a Dagster webserver's /graphql; GraphQL errors raise."""

    def __init__(self, base_url: str):
        self.url = base_url + "/graphql"

    def __call__(self, query: str, **variables) -> dict:
        response = requests.post(
            self.url, json={"query": query, "variables": variables}, timeout=60
        )
        response.raise_for_status()
        body = response.json()
        if body.get("errors"):
            raise AssertionError(f"GraphQL errors: {body['errors']}")
        return body["data"]


def artifacts_dir() -> Path:
    """Where screenshots go: $MRDIFF_TEST_ARTIFACTS, else <repo>/test-artifacts."""
    path = Path(os.environ.get("MRDIFF_TEST_ARTIFACTS") or REPO / "test-artifacts")
    path.mkdir(parents=True, exist_ok=True)
    return path
