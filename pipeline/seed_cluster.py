"""The seed study's engine: dagster-dask's executor on a dask.distributed cluster.

Every step of a seed-study run is a dask task on one of the cluster's workers; the Dagster
run itself (its orchestration) stays in the process that launched it. ``SeedCluster``
starts a scheduler and N single-threaded workers on 127.0.0.1 as child processes (the
same commands start them on other machines, deploy/README.md); each worker offers the
``training`` resource that the training steps ask for, so on a mixed cluster only GPU
workers (started with ``--resources training=1``) take them.

This module is also the workers' ``--preload``: ``dask_setup`` caps torch's threads at the
worker's thread budget, since the stages set their own thread counts and N workers on N
cores must not each use all of them.
"""

import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import dagster as dg
from dagster._core.execution.context.system import PlanOrchestrationContext
from dagster_dask.executor import DASK_RESOURCE_REQUIREMENTS_KEY, DaskExecutor, dask_executor

# The environment variable that names the scheduler when the run config does not.
SCHEDULER_ENV = "MRDIFF_DASK_SCHEDULER"
# Torch threads per worker process; the workers' environment sets it.
WORKER_THREADS_ENV = "MRDIFF_WORKER_TORCH_THREADS"
# Steps tagged with this need a worker that offers the dask resource `training`.
TRAINING_RESOURCE = "training"
TRAINING_TAGS = {DASK_RESOURCE_REQUIREMENTS_KEY: json.dumps({TRAINING_RESOURCE: 1})}

DASK = str(Path(sys.executable).with_name("dask"))


class _Serialized:
    """A Dagster value that dask ships without looking inside; unpickled, it is the value.

    dask walks every tuple among a task's arguments, and a partitioned run's DagsterRun (a
    NamedTuple) holds @record values that refuse iteration, so dagster-dask cannot submit a
    partition's steps. Pickled as its Dagster serialisation, it crosses untouched.
    """

    def __init__(self, value):
        self._text = dg.serialize_value(value)

    def __reduce__(self):
        return dg.deserialize_value, (self._text,)


class _RunScopedContext(PlanOrchestrationContext):
    """The run's orchestration context as dagster-dask's executor reads it: the job name
    unique to the run and the run itself shipped serialised.

    dagster-dask names each dask task ``<job name>.<step key>``, and a dask scheduler treats
    two tasks of one name as one: two partitions of one asset job running at once would get
    each other's results. With the run id in the name every run's tasks are its own.
    """

    def __init__(self, context: PlanOrchestrationContext):
        super().__init__(
            context.plan_data,
            context.log,
            context.executor,
            context.output_capture,
            context.resume_from_failure,
        )

    @property
    def dagster_run(self):
        return _Serialized(self.plan_data.dagster_run)

    @property
    def run_id(self) -> str:
        return self.plan_data.dagster_run.run_id

    @property
    def run_config(self):
        return self.plan_data.dagster_run.run_config

    @property
    def job_name(self) -> str:
        return f"{self.plan_data.dagster_run.job_name}.{self.run_id}"


class RunScopedDaskExecutor(DaskExecutor):
    """dagster-dask's executor, each run's tasks named apart from every other run's and
    partitioned runs submitted intact."""

    def execute(self, plan_context, execution_plan):
        return super().execute(_RunScopedContext(plan_context), execution_plan)


_CLUSTER_CHOICES = dask_executor.config_schema.as_field().config_type.fields["cluster"]


@dg.executor(
    name="dask",
    requirements=dg.multiple_process_executor_requirements(),
    config_schema={
        "cluster": dg.Field(
            _CLUSTER_CHOICES.config_type,
            is_required=False,
            description=f"dagster-dask's cluster; absent: the scheduler at ${SCHEDULER_ENV}.",
        )
    },
)
def seed_study_executor(init_context) -> RunScopedDaskExecutor:
    """Steps on a dask.distributed cluster: an existing scheduler (the default, from
    $MRDIFF_DASK_SCHEDULER) or any cluster dagster-dask starts (local, slurm, pbs, ...)."""
    cluster = init_context.executor_config.get("cluster")
    if not cluster:
        address = os.environ.get(SCHEDULER_ENV, "").strip()
        if not address:
            raise dg.DagsterInvalidConfigError(
                f"the seed study runs on a dask cluster: set ${SCHEDULER_ENV} to its scheduler "
                "(python -m pipeline.seed_runs starts one) or give execution.config.cluster",
                [],
                None,
            )
        cluster = {"existing": {"address": address}}
    ((kind, settings),) = cluster.items()
    return RunScopedDaskExecutor(kind, settings)


def dask_setup(worker) -> None:
    """Worker preload: torch uses at most the worker's threads, whatever a stage asks for."""
    from mrdiff.numerics import cap_torch_threads  # torch only in the workers

    cap_torch_threads(int(os.environ.get(WORKER_THREADS_ENV) or worker.state.nthreads))
    # dask cannot size a step's Dagster events (@records refuse iteration) and warns three
    # times a step before it falls back to an estimate, which is all it needs.
    logging.getLogger("distributed.sizeof").setLevel(logging.ERROR)


def worker_environment(threads: int, base: dict | None = None) -> dict[str, str]:
    """A worker's environment: the caller's (its homes, its tracking URI) with every native
    thread pool at the worker's thread count."""
    env = dict(os.environ if base is None else base)
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", WORKER_THREADS_ENV):
        env[name] = str(threads)
    return env


class SeedCluster:
    """A dask scheduler and ``workers`` worker processes on 127.0.0.1, stopped on exit."""

    def __init__(
        self, workers: int, *, threads: int = 1, echo: bool = False, start_timeout_s: float = 90.0
    ):
        """``echo``: the workers write to this process's output (the steps' Dagster log
        lines, which the launching runs do not print) instead of a log file."""
        if workers < 1 or threads < 1:
            raise ValueError(f"workers and threads must be >= 1, got {workers} and {threads}")
        self.workers, self.threads, self.start_timeout_s = workers, threads, start_timeout_s
        self.echo = echo
        self._processes: list[subprocess.Popen] = []
        self._directory: tempfile.TemporaryDirectory | None = None
        self.address = ""

    def __enter__(self) -> "SeedCluster":
        self._directory = tempfile.TemporaryDirectory(prefix="mrdiff-dask-")
        scratch = Path(self._directory.name)
        scheduler_file = scratch / "scheduler.json"
        env = worker_environment(self.threads)
        try:
            self._start(
                [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
                + ["--scheduler-file", str(scheduler_file)],
                env,
                scratch / "scheduler.log",
            )
            self.address = self._wait_for_scheduler(scheduler_file)
            for index in range(self.workers):
                self._start(
                    [DASK, "worker", self.address, "--name", f"worker-{index}"]
                    + ["--nthreads", str(self.threads), "--host", "127.0.0.1", "--no-dashboard"]
                    + ["--resources", f"{TRAINING_RESOURCE}=1", "--memory-limit", "0"]
                    # No nanny: one process per worker, half the start-up and a quick stop.
                    + ["--no-nanny"]
                    + ["--preload", __name__, "--local-directory", str(scratch / f"w{index}")],
                    env,
                    None if self.echo else scratch / f"worker-{index}.log",
                )
            self._wait_for_workers()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        for process in reversed(self._processes):  # workers first, the scheduler last
            if process.poll() is None:
                process.terminate()
        for process in self._processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        self._processes.clear()
        if self._directory is not None:
            self._directory.cleanup()
            self._directory = None

    def _start(self, command: list[str], env: dict[str, str], log: Path | None) -> None:
        if log is None:
            self._processes.append(subprocess.Popen(command, env=env))
            return
        with open(log, "w") as out:
            self._processes.append(
                subprocess.Popen(command, env=env, stdout=out, stderr=subprocess.STDOUT)
            )

    def _logs(self) -> str:
        scratch = Path(self._directory.name)
        return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in scratch.glob("*.log"))

    def _wait_for_scheduler(self, scheduler_file: Path) -> str:
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if self._processes[0].poll() is not None:
                raise RuntimeError(f"the dask scheduler exited:\n{self._logs()}")
            if scheduler_file.is_file():
                try:
                    return json.loads(scheduler_file.read_text())["address"]
                except (ValueError, KeyError):  # written but not complete yet
                    pass
            time.sleep(0.2)
        raise TimeoutError(f"no dask scheduler after {self.start_timeout_s:.0f} s:\n{self._logs()}")

    def _wait_for_workers(self) -> None:
        from dask.distributed import Client

        with Client(self.address, timeout=self.start_timeout_s) as client:
            client.wait_for_workers(self.workers, timeout=self.start_timeout_s)

    def worker_pids(self) -> dict[str, int]:
        """worker address -> the pid of the process that runs its tasks."""
        from dask.distributed import Client

        with Client(self.address, timeout=30) as client:
            return client.run(os.getpid)
