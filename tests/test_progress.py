"""Progress reports of long stages: throttled by time (a fake clock), and under real Dagster."""

import time

import dagster as dg
import pytest
from mlflow import MlflowClient

from mrdiff.diffusion.model import DiffusionConfig
from mrdiff.planning.methods import PlanningConfig
from mrdiff.rl.mappo import MappoConfig
from mrdiff.rl.maze_policy import MazePolicyConfig
from mrdiff.rl.trajectories import TrajectoryConfig
from pipeline import home, progress
from pipeline.assets.coordination import MappoCriticConfig
from pipeline.assets.diffusion import DiffusionStageConfig
from pipeline.assets.planning import GuidedPlansConfig
from pipeline.assets.single_agent import PolicyConfig, TrajectoriesConfig
from pipeline.progress import STAGES, Measure, Progress
from pipeline.stage import StageResult, config_dict, materialize
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def make(measure, params=None, every_s=8.0):
    clock, said, recorded = FakeClock(), [], []
    reporter = Progress(
        "stage",
        measure,
        params or {},
        say=said.append,
        record=lambda step, metrics: recorded.append((step, dict(metrics))),
        every_s=every_s,
        clock=clock,
    )
    return reporter, clock, said, recorded


def progress_points(recorded):
    return [(step, m) for step, m in recorded if "progress/elapsed_s" in m]


def test_reports_are_throttled_by_time_not_by_steps():
    reporter, clock, said, recorded = make(Measure(1000, key=("loss",)))
    # 100 calls, one every 0.5 s: 50 s of training.
    for i in range(100):
        reporter(i * 10, {"loss": 1.0 / (i + 1), "other": 3.0})
        clock.now += 0.5
    # At once on the first call, then every 8 s: t = 0, 8, 16, ..., 48.
    assert len(said) == 7
    assert said[0] == "stage: 0% (0 of 1,000 steps), 0 s elapsed, ETA ?; loss=1"
    assert said[1] == "stage: 16% (160 of 1,000 steps), 8 s elapsed, ETA 42 s; loss=0.05882"
    # Every call's metrics reach MLflow; the reports add progress/* at their step.
    assert sum("loss" in m for _, m in recorded) == 100
    points = progress_points(recorded)
    assert [step for step, _ in points] == [0, 160, 320, 480, 640, 800, 960]
    step, figures = points[1]
    assert figures == {
        "progress/elapsed_s": 8.0,
        "progress/share": 0.16,
        "progress/eta_s": pytest.approx(42.0),
    }
    reporter.finish()
    assert said[-1].startswith("stage: 99% (990 of 1,000 steps), 50 s elapsed, ETA 1 s")


def test_a_metric_counts_done_and_epochs_extrapolate_along_steps():
    reporter, clock, said, _ = make(
        Measure("n", done="kept", unit="kept", key=("failure_share",)), {"n": 200}
    )
    reporter(256, {"failure_share": 0.1})  # no 'kept' yet: share unknown
    assert said[-1] == "stage: 0% (0 of 200 kept), 0 s elapsed, ETA ?; failure_share=0.1"
    clock.now += 10
    reporter(512, {"kept": 50, "failure_share": 0.2})
    assert said[-1] == "stage: 25% (50 of 200 kept), 10 s elapsed, ETA 30 s; failure_share=0.2"
    clock.now += 10
    reporter(768, {"kept": 230, "failure_share": 0.1})  # the last batch overshoots
    assert said[-1] == "stage: 100% (200 kept), 20 s elapsed, finishing; failure_share=0.1"

    epochs, clock, said, _ = make(
        Measure("epochs", done="epoch", unit="epochs", by_step=True), {"epochs": 4}, every_s=1
    )
    epochs(1, {"loss": 1.0})
    clock.now += 5
    epochs(88, {"epoch": 1, "epoch_loss": 0.5})  # epoch 1 ends at step 88
    assert epochs.done() == 1
    clock.now += 2.5
    epochs(132, {"loss": 0.4})  # half way through epoch 2
    assert epochs.done() == pytest.approx(1.5)
    assert said[-1].startswith("stage: 38% (1.5 of 4 epochs), 8 s elapsed, ETA 12 s")


def test_heartbeat_reports_only_when_the_library_is_silent():
    reporter, clock, said, recorded = make(Measure(10), every_s=8)
    reporter(1, {"loss": 2.0})
    clock.now += 7.9
    assert not reporter.beat() and len(said) == 1
    clock.now += 0.2
    assert reporter.beat()
    assert said[-1] == (
        "stage: 10% (1 of 10 steps), 8 s elapsed, ETA 1 min 13 s (last figures 8 s ago); loss=2"
    )
    # The heartbeat thread never writes to MLflow (the buffer belongs to the stage's thread).
    assert len(progress_points(recorded)) == 1


def test_without_a_measure_a_report_names_the_step_and_the_latest_figures():
    reporter, clock, said, _ = make(None)
    reporter(4096, {"a": 1.5, "b": 2.0, "c": 3, "d": 4, "e": 5})
    assert said == ["stage: step 4,096, 0 s elapsed; a=1.5 b=2 c=3 d=4"]


def test_a_total_path_missing_from_the_params_is_named_and_does_not_fail_the_stage():
    with pytest.raises(KeyError, match="'ppo.total_steps' is not in the stage's params"):
        Measure("ppo.total_steps").total_of({"ppo": {}})
    reporter, _, said, _ = make(Measure("ppo.total_steps"), {"ppo": {}})
    reporter(64, {"loss": 1.0})
    assert said[0] == (
        "stage: progress reports steps only (\"progress total 'ppo.total_steps' is not in "
        "the stage's params\")"
    )
    assert said[1] == "stage: step 64, 0 s elapsed; loss=1"


def test_every_stage_measure_resolves_against_its_paper_params():
    # The params each asset hands materialize() (pipeline/assets/*.py), from the defaults.
    params = {
        "single_agent_policy": config_dict(PolicyConfig().to_library()),
        "trajectories": config_dict(TrajectoriesConfig().to_library()),
        "diffusion_checkpoint": DiffusionStageConfig().model_dump(),
        "mappo_critic": config_dict(MappoCriticConfig().to_library()),
        "guided_plans": GuidedPlansConfig().model_dump(),
    }
    totals = {name: STAGES[name].total_of(p) for name, p in params.items()}
    assert totals == {  # the library's defaults are the paper profile (tests/test_defaults.py)
        "single_agent_policy": MazePolicyConfig().ppo.total_steps,
        "trajectories": TrajectoryConfig().n_trajectories,
        "diffusion_checkpoint": DiffusionConfig().epochs,
        "mappo_critic": MappoConfig().ppo.total_steps,
        "guided_plans": len(PlanningConfig().methods) * len(GuidedPlansConfig().scenarios),
    }
    assert totals["single_agent_policy"] == 400_000 and totals["guided_plans"] == 27  # 9 x 3


class SlowConfig(dg.Config):
    silent_s: float = 1.5


@dg.asset(code_version="1")
def slow(context: dg.AssetExecutionContext, config: SlowConfig, tracking: MlflowTracking):
    def compute(log):
        for step in range(4):
            log(step, {"loss": 1.0 / (step + 1)})
            time.sleep(0.15)
        time.sleep(config.silent_s)  # a sampler that never calls log
        return StageResult({"ok": True})

    return materialize(context, tracking, config=config, compute=compute, progress=Measure(4))


def test_a_real_materialisation_reports_through_silence_and_to_mlflow(instance, monkeypatch):
    monkeypatch.setattr(progress, "EVERY_S", 0.25)
    result = dg.materialize(
        [slow],
        instance=instance,
        resources={"io_manager": VersionedIOManager(), "tracking": MlflowTracking()},
    )
    lines = [e.user_message for e in instance.all_logs(result.run_id) if "slow: " in e.user_message]
    assert lines[0] == "slow: 0% (0 of 4 steps), 0 s elapsed, ETA ?; loss=1"
    # Which steps fall on a report depends on the scheduler (a step and a heartbeat may race);
    # what every line says must follow the steps: shares of 4 steps, never going back.
    shares = [int(line.removeprefix("slow: ").split("%")[0]) for line in lines]
    assert shares == sorted(shares) and set(shares) <= {0, 25, 50, 75}
    # The 1.5 s without a log call still got heartbeat lines (every 0.25 s, a loaded CPU aside).
    times = [e.timestamp for e in instance.all_logs(result.run_id) if "slow: " in e.user_message]
    assert len(lines) >= 6
    assert max(b - a for a, b in zip(times, times[1:], strict=False)) < 1.0
    assert lines[-1].startswith("slow: 75% (3 of 4 steps)")  # the closing line
    (mat,) = result.asset_materializations_for_node("slow")
    client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
    share = client.get_metric_history(mat.metadata["mlflow_run_id"].value, "progress/share")
    assert [m.value for m in share][0] == 0.0
    assert max(m.value for m in share) == 0.75
    assert all(b.timestamp >= a.timestamp for a, b in zip(share, share[1:], strict=False))
