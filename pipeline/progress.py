"""Progress of a long stage: a line at least every EVERY_S seconds, throttled by time.

The library calls ``log(step, metrics)`` as often as it likes (every PPO update, every
diffusion step). ``Progress`` turns that stream into a report every EVERY_S seconds of
the stage's share done, its elapsed time, an ETA and its key figures, for the Dagster log
and as ``progress/*`` step metrics for MLflow. A heartbeat thread reports when the library
is silent for longer (a sampler running, a file being written), so a user never waits more
than about EVERY_S seconds for a sign of life. How each stage measures "done" is declared
once, in STAGES below.
"""

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

EVERY_S = 8.0
"""Seconds between reports; a report also needs a log call or a heartbeat, so the gaps a
user sees stay under about 10 s."""


@dataclass(frozen=True)
class Measure:
    """How far a stage has got: ``done`` out of ``total``, and the figures a report shows.

    ``total``: a number, a dotted path into the stage's params (``"ppo.total_steps"``) or a
    function of the params. ``done``: ``"step"`` (the step of the log call) or the name of
    a metric that counts the done units (``"kept"``). With ``by_step``, ``done`` is
    extrapolated along the steps between the calls that carry it (epochs: one per epoch's
    last step). ``key``: the metrics shown, in order.
    """

    total: float | str | Callable[[Mapping[str, Any]], float]
    done: str = "step"
    unit: str = "steps"
    key: tuple[str, ...] = ()
    by_step: bool = False

    def total_of(self, params: Mapping[str, Any]) -> float:
        if callable(self.total):
            return float(self.total(params))
        if isinstance(self.total, str):
            value: Any = params
            for part in self.total.split("."):
                if not isinstance(value, Mapping) or part not in value:
                    raise KeyError(f"progress total {self.total!r} is not in the stage's params")
                value = value[part]
            return float(value)
        return float(self.total)


# The stages' own measures; a stage without one reports its step and latest figures.
STAGES: dict[str, Measure] = {
    "single_agent_policy": Measure(
        "ppo.total_steps", unit="env steps", key=("rolling_success", "episode_return")
    ),
    "trajectories": Measure(
        "n_trajectories", done="kept", unit="trajectories kept", key=("failure_share",)
    ),
    "diffusion_checkpoint": Measure(
        "epochs", done="epoch", unit="epochs", key=("loss", "epoch_loss"), by_step=True
    ),
    "mappo_critic": Measure(
        "ppo.total_steps", unit="rows", key=("rolling_success", "formation_error")
    ),
    "guided_plans": Measure(
        lambda p: len(p["scenarios"]) * len(p["methods"]),
        done="plans_done",
        unit="scenario x method plans",
        key=("plan_seconds",),
    ),
}


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, rest = divmod(round(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {rest:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def _amount(value: float) -> str:
    """A count done: whole, or one decimal where extrapolated (1.4 epochs)."""
    return _figure(value) if value == int(value) else f"{value:.1f}"


def _figure(value: float) -> str:
    return f"{value:,.0f}" if abs(value) >= 1000 and value == int(value) else f"{value:.4g}"


class Progress:
    """Wraps the MLflow ``log`` callback of one stage with throttled progress reports.

    ``say(line)`` writes a report line (the Dagster log); ``record(step, metrics)`` gets
    every call's metrics and the reports' ``progress/*`` figures (MLflow). ``clock`` is
    ``time.monotonic`` but for tests.
    """

    def __init__(
        self,
        name: str,
        measure: Measure | None,
        params: Mapping[str, Any],
        *,
        say: Callable[[str], None],
        record: Callable[[int, Mapping[str, float]], None],
        every_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.name, self._say, self._record, self._clock = name, say, record, clock
        try:
            self.total = measure.total_of(params) if measure else None
        except (KeyError, TypeError, ValueError) as exc:  # a report is never worth a failed stage
            say(f"{name}: progress reports steps only ({exc})")
            measure, self.total = None, None
        self.measure = measure
        self.every_s = EVERY_S if every_s is None else every_s  # read now: tests lower it
        self.start = self._last_report = self._last_call = clock()
        self._reported = False
        self._step = 0
        self._figures: dict[str, float] = {}
        self._done_at: tuple[float, int] | None = None  # (done, step) of the last carrier
        self._lock = threading.Lock()
        self.reports = 0

    def __call__(self, step: int, metrics: Mapping[str, float]) -> None:
        """The ``log(step, metrics)`` callback the library gets."""
        self._record(step, metrics)
        with self._lock:
            self._step, self._last_call = int(step), self._clock()
            self._figures.update({k: float(v) for k, v in metrics.items()})
            done_metric = self.measure.done if self.measure else "step"
            if done_metric != "step" and done_metric in metrics:
                self._done_at = (float(metrics[done_metric]), int(step))
            due = not self._reported or self._clock() - self._last_report >= self.every_s
        if due:
            self.report(to_mlflow=True)

    def done(self) -> float | None:
        """Units done so far (None while unknown: no carrier of ``done`` seen yet)."""
        if self.measure is None or self.measure.done == "step":
            return float(self._step)
        if self._done_at is None:
            return None
        done, at = self._done_at
        if self.measure.by_step and at > 0 and self._step > at:
            done = max(done, self._step * done / at)
        return done

    def elapsed(self) -> float:
        return self._clock() - self.start

    def line(self) -> tuple[str, dict[str, float]]:
        """The report line now, and its ``progress/*`` figures."""
        elapsed = self.elapsed()
        done = self.done()
        figures = {"progress/elapsed_s": elapsed}
        if self.total and done is not None:
            done = min(done, self.total)  # the last batch of trajectories overshoots
            share = done / self.total
            figures["progress/share"] = share
            eta = elapsed * (1 - share) / share if share > 0 else None
            if eta is not None:
                figures["progress/eta_s"] = eta
            if share >= 1:  # what is left (evaluation, figures, the store) is not measured
                head = (
                    f"100% ({_figure(self.total)} {self.measure.unit}), "
                    f"{_duration(elapsed)} elapsed, finishing"
                )
            else:
                head = (
                    f"{share:.0%} ({_amount(done)} of {_figure(self.total)} {self.measure.unit}),"
                    f" {_duration(elapsed)} elapsed,"
                    f" ETA {_duration(eta) if eta is not None else '?'}"
                )
        elif self.total:
            unit = f"{_figure(self.total)} {self.measure.unit}"
            head = f"0% (0 of {unit}), {_duration(elapsed)} elapsed, ETA ?"
        else:
            head = f"step {self._step:,}, {_duration(elapsed)} elapsed"
        names = self.measure.key if self.measure and self.measure.key else list(self._figures)[:4]
        shown = " ".join(f"{n}={_figure(self._figures[n])}" for n in names if n in self._figures)
        quiet = self._clock() - self._last_call
        if quiet >= self.every_s:  # a heartbeat: the figures are not new
            head += f" (last figures {_duration(quiet)} ago)" if shown else ""
        return f"{self.name}: {head}" + (f"; {shown}" if shown else ""), figures

    def report(self, *, to_mlflow: bool) -> None:
        with self._lock:
            text, figures = self.line()
            self._last_report, self._reported = self._clock(), True
            self.reports += 1
            step = self._step
        self._say(text)
        if to_mlflow:  # only from the thread that owns the MLflow buffer
            self._record(step, figures)

    def beat(self) -> bool:
        """A heartbeat: report when nothing was reported for ``every_s``; True if it did."""
        with self._lock:
            due = self._clock() - self._last_report >= self.every_s
        if due:
            self.report(to_mlflow=False)
        return due

    def finish(self) -> None:
        """The closing line (100 % when the measure was met)."""
        self.report(to_mlflow=True)


class Heartbeat:
    """A daemon thread calling ``progress.beat()`` every ``every_s`` / 4 seconds."""

    def __init__(self, progress: Progress, every_s: float):
        self._progress, self._period = progress, max(0.01, every_s / 4)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mrdiff-progress", daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            try:
                self._progress.beat()
            except Exception:  # a lost heartbeat line must never fail the stage
                pass

    def __enter__(self) -> "Heartbeat":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
