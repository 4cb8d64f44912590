"""executed_plans and execution_table under real Dagster, MLflow and the store, on the tiny
profile: lineage, cache, figures and the GIF, config errors at the edge."""

import dagster as dg
import numpy as np
import pandas as pd
import pytest
from mlflow import MlflowClient
from tiny_profile import TINY_PIPELINE_OPS

from pipeline import home
from pipeline.assets.execution import (
    CleanRunsCheckConfig,
    GoalReachCheckConfig,
    TrackingCheckConfig,
    executed_clean_runs,
    executed_goal_reach,
    executed_plans,
    executed_tracking_error,
)
from pipeline.definitions import defs
from pipeline.storage import VersionedIOManager, load_latest
from pipeline.tracking import MlflowTracking

pytestmark = pytest.mark.slow

ASSETS = list(defs.assets)
EXECUTION = {"executed_plans", "execution_table"}


def run(instance, selection=None, **execution):
    config = {**TINY_PIPELINE_OPS["executed_plans"]["config"], **execution}
    ops = {**TINY_PIPELINE_OPS, "executed_plans": {"config": config}}
    if selection is not None:  # Dagster accepts config only for the selected ops
        ops = {k: v for k, v in ops.items() if k in {s.to_user_string() for s in selection}}
    return dg.materialize(
        [*ASSETS, *defs.asset_checks],
        instance=instance,
        selection=selection,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={"ops": ops},
        raise_on_error=False,
    )


def materialisation(result, name):
    (mat,) = result.asset_materializations_for_node(name)
    return mat.metadata


def hits(result) -> dict[str, bool]:
    return {
        a.key.to_user_string(): m.metadata["cache_hit"].value
        for a in ASSETS
        for m in result.asset_materializations_for_node(a.key.to_user_string())
    }


def test_executed_plans_lineage_cache_figures_and_edge(instance):
    graph = defs.resolve_asset_graph()
    parents = {
        name: {p.to_user_string() for p in graph.get(dg.AssetKey(name)).parent_keys}
        for name in EXECUTION
    }
    assert parents == {
        "executed_plans": {"guided_plans"},
        "execution_table": {"executed_plans", "metric_table"},
    }

    first = run(instance)
    assert first.success
    assert EXECUTION <= set(hits(first)) and not any(hits(first).values())
    plans = load_latest(instance, "guided_plans")
    executed = load_latest(instance, "executed_plans")
    keys = ["scenario", "method", "repeat", "agent", "t"]
    joined = plans.merge(executed, on=keys, suffixes=("_plan", ""), validate="one_to_one")
    assert len(joined) == len(plans) == len(executed) == 5 * 2 * (4 + 8) * 176
    np.testing.assert_array_equal(joined.plan_x, joined.x_plan)  # each car drove its own plan
    assert (executed[executed.t == 0].tracking_error_m < 0.01).all()  # placed at the start
    table = load_latest(instance, "execution_table")
    metrics = load_latest(instance, "metric_table")
    assert len(table) == 5 * 2 * 2  # methods x repeats x scenarios
    planned = table.merge(metrics, on=["scenario", "method", "repeat"], suffixes=("", "_m"))
    np.testing.assert_allclose(planned.r_agent_planned, planned.r_agent_m)
    for column in ("car_contact_pct", "wall_contact_pct", "goal_reach_pct"):
        assert table[column].between(0, 100).all()

    # MLflow: lineage tags, the figures and the GIF in the executed_plans run.
    client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
    meta = materialisation(first, "executed_plans")
    run_id = meta["mlflow_run_id"].value
    tags = client.get_run(run_id).data.tags
    assert tags["mrdiff.upstream.guided_plans"] == (
        materialisation(first, "guided_plans")["mlflow_source_run_id"].value
    )
    table_tags = client.get_run(materialisation(first, "execution_table")["mlflow_run_id"].value)
    assert {"mrdiff.upstream.executed_plans", "mrdiff.upstream.metric_table"} <= set(
        table_tags.data.tags
    )
    logged = {a.path for a in client.list_artifacts(run_id, "figures")}
    gif = meta["gif_artifact"].value
    assert {"figures/executed_paper.png", "figures/executed_team8.png", gif} <= logged
    assert gif == "figures/execution_team8_collision_cost_profiled_r0.gif"  # the profile's
    with open(meta["gif"].value, "rb") as f:
        assert f.read(6) == b"GIF89a"
    assert "data:image/png;base64," in meta["figure_executed_paper"].value
    summary = materialisation(first, "execution_table")["table_summary"].value
    assert "data:image/png;base64," in (
        materialisation(first, "execution_table")["figure_execution_paper"].value
    )
    assert "| paper | guided |" in summary and "car-car contact %" in summary
    assert "| team8 | guided |" in summary
    checks = {e.check_name: e.passed for e in first.get_asset_check_evaluations()}
    assert checks["tracking_error"] and checks["goal_reach"]

    # Unchanged: every asset is a cache hit and the GIF link points at the source run's file.
    again = run(instance)
    assert again.success and all(hits(again).values())
    assert materialisation(again, "executed_plans")["gif"].value == meta["gif"].value
    # A follower knob recomputes exactly the two execution assets.
    retuned = run(instance, follower={"speed_gain": 1.0})
    assert retuned.success
    assert {k for k, hit in hits(retuned).items() if not hit} == EXECUTION
    # A bad value fails at the edge with the field's name.
    bad = run(instance, selection=[executed_plans.key], follower={"speed_gain": -1.0})
    assert not bad.success
    message = str(bad.failure_data_for_node("executed_plans").error)
    assert "executed_plans.config.follower.speed_gain = -1.0 is not accepted" in message


def _executed(errors: list[float], at_goal: list[bool], method: str) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "scenario": "s",
            "method": method,
            "repeat": 0,
            "agent": np.arange(len(errors)),
            "t": 1,
            "tracking_error_m": errors,
            "at_goal": at_goal,
        }
    )


def test_checks_hold_the_configured_methods_to_their_thresholds():
    table = pd.concat(
        [
            _executed([0.1, 0.3, 0.2, 0.2], [True, True, True, False], "baseline"),
            _executed([2.0, 2.0, 2.0, 2.0], [False] * 4, "guided"),
        ]
    )
    base = ["baseline"]
    tracking = executed_tracking_error(TrackingCheckConfig(max_mean_error=0.2, methods=base), table)
    assert tracking.passed  # baseline 0.2 m; guided is reported, not held
    assert tracking.metadata["mean_tracking_error_m"].value == pytest.approx(
        {"baseline": 0.2, "guided": 2.0}
    )
    strict = executed_tracking_error(TrackingCheckConfig(max_mean_error=0.19, methods=base), table)
    assert not strict.passed
    both = executed_tracking_error(
        TrackingCheckConfig(max_mean_error=0.3, methods=["baseline", "guided"]), table
    )
    assert not both.passed
    assert not executed_goal_reach(GoalReachCheckConfig(min_share=0.95, methods=base), table).passed
    assert executed_goal_reach(GoalReachCheckConfig(min_share=0.75, methods=base), table).passed


def test_a_clean_run_touches_nothing_at_any_time_and_ends_with_every_car_at_its_goal():
    # Two cars, two timesteps, per (scenario, method, repeat) run.
    rows = []
    for repeat, (car, wall, at_goal) in enumerate(
        [
            ([False] * 4, [False] * 4, [False, False, True, True]),  # clean
            ([False, True, False, False], [False] * 4, [True] * 4),  # cars touch once
            ([False] * 4, [False] * 4, [True, True, True, False]),  # car 1 short at the end
            ([False] * 4, [False, False, False, True], [True] * 4),  # a wall at the last step
        ]
    ):
        for k in range(4):
            rows.append(
                {"scenario": "s", "method": "m", "repeat": repeat, "agent": k % 2, "t": k // 2,
                 "car_contact": car[k], "wall_contact": wall[k], "at_goal": at_goal[k]}
            )  # fmt: skip
    table = pd.DataFrame(rows)
    check = executed_clean_runs(CleanRunsCheckConfig(min_share=0.25, methods=["m"]), table)
    assert check.passed
    meta = {k: v.value for k, v in check.metadata.items()}
    assert meta["clean_share"] == {"s.m": 0.25} and meta["runs"] == {"s.m": 4.0}
    assert meta["runs_with_car_contact"] == {"s.m": 0.25}
    # The per-timestep shares beside it: 1 of 16 robot-timesteps each.
    assert meta["car_contact_share_of_robot_steps"] == {"s.m": 1 / 16}
    assert meta["wall_contact_share_of_robot_steps"] == {"s.m": 1 / 16}
    assert not executed_clean_runs(CleanRunsCheckConfig(min_share=0.3, methods=["m"]), table).passed
    # A method the run did not plan is no pass.
    assert not executed_clean_runs(CleanRunsCheckConfig(), table).passed
