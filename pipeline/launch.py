"""Dagster CLI runs launched from Python: one `dagster asset materialize` process per
partition (the lambda sweep, the seed study), each with its own output and exit status."""

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

DAGSTER = str(Path(sys.executable).with_name("dagster"))


def materialize_command(
    location: str, select: str, config: str | None = None, partition: str | None = None
) -> list[str]:
    """`dagster asset materialize` of `select` in the code location (a module name)."""
    command = [DAGSTER, "asset", "materialize", "-m", location, "--select", select]
    if partition is not None:
        command += ["--partition", partition]
    return command + (["-c", config] if config else [])


def run_partitions(
    label: str, partitions: list[str], command: Callable[[str], list[str]], workers: int
) -> dict[str, int]:
    """command(partition) as its own process for each partition, `workers` at a time;
    returns partition -> exit status. Each process's output goes to this one's."""
    running: dict[str, subprocess.Popen] = {}
    pending, status = list(partitions), {}
    while pending or running:
        while pending and len(running) < workers:
            partition = pending.pop(0)
            print(f"{label}[{partition}]: started", flush=True)
            running[partition] = subprocess.Popen(command(partition), env=os.environ)
        for partition, process in list(running.items()):
            if process.poll() is not None:
                status[partition] = process.returncode
                print(f"{label}[{partition}]: exit {process.returncode}", flush=True)
                del running[partition]
        time.sleep(0.5)
    return status
