"""guided_plans and metric_table under real Dagster, MLflow and the store, on a tiny profile."""

import dagster as dg
import pytest
from mlflow import MlflowClient
from tiny_profile import TINY_PIPELINE_OPS

from pipeline import home
from pipeline.assets.planning import guided_plans
from pipeline.definitions import defs
from pipeline.storage import VersionedIOManager, load_latest
from pipeline.tracking import MlflowTracking

pytestmark = pytest.mark.slow

ASSETS = list(defs.assets)


def run(instance, selection=None, **planning):
    tiny = TINY_PIPELINE_OPS["guided_plans"]["config"]
    ops = {**TINY_PIPELINE_OPS, "guided_plans": {"config": {**tiny, "repeats": 2, **planning}}}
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


def hits(result) -> dict[str, bool]:
    """asset -> whether its materialisation in this run was a cache hit."""
    out = {}
    for asset in ASSETS:
        name = asset.key.to_user_string()
        for materialization in result.asset_materializations_for_node(name):
            out[name] = materialization.metadata["cache_hit"].value
    return out


def test_six_assets_plans_metrics_and_partial_rerun(instance):
    first = run(instance)
    assert first.success
    assert set(hits(first)) == {a.key.to_user_string() for a in ASSETS}
    plans = load_latest(instance, "guided_plans")
    metrics = load_latest(instance, "metric_table")
    methods = TINY_PIPELINE_OPS["guided_plans"]["config"]["methods"]
    assert set(plans.method) == set(methods)
    # methods x repeats x robots (paper, team8) x H
    assert len(plans) == len(methods) * 2 * (4 + 8) * 176
    assert len(metrics) == len(methods) * 2 * 2 and (metrics.goal_error_m < 1e-4).all()
    assert metrics.collision_free.dtype == bool and metrics.paired.all()
    (table,) = first.asset_materializations_for_node("metric_table")
    for name in ("paper", "team8"):
        assert f"| {name} | guided |" in table.metadata["table_summary"].value
        assert "data:image/png;base64," in table.metadata[f"figure_rates_{name}"].value
    # MLflow holds the metric summary of the metric_table run.
    client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
    run_id = table.metadata["mlflow_run_id"].value
    logged = client.get_run(run_id).data.metrics
    paper_baseline = metrics[(metrics.scenario == "paper") & (metrics.method == "baseline")]
    assert logged["paper.baseline.r_agent_mean"] == pytest.approx(paper_baseline.r_agent.mean())
    # Changing lambda recomputes guided_plans and metric_table only.
    second = run(instance, guidance={"scale": 3.0})
    assert second.success
    recomputed = {k for k, hit in hits(second).items() if not hit}
    assert recomputed == {"guided_plans", "metric_table", "executed_plans", "execution_table"}
    # A bad value fails at the edge with the field's name, before any compute.
    bad = run(instance, selection=[guided_plans.key], guidance={"scale": -1.0})
    assert not bad.success
    message = str(bad.failure_data_for_node("guided_plans").error)
    assert "guided_plans.config.guidance.scale = -1.0 is not accepted" in message
    assert "greater than or equal to 0" in message
    bad = run(instance, selection=[guided_plans.key], scenarios=["nowhere"])
    message = str(bad.failure_data_for_node("guided_plans").error)
    assert "guided_plans.config.scenarios = 'nowhere' is not accepted: unknown scenario" in message
    # What was computed before is still the latest value.
    assert load_latest(instance, "metric_table").shape == metrics.shape


def test_an_edited_scenario_file_is_replanned(instance, tmp_path):
    scenario = tmp_path / "mine.yaml"
    text = "name: mine\nstart: [-11, -11]\ngoal: [11, 11]\n"
    text += "offsets: [[1, 0], [-1, 0], [0, 1], [0, -1]]\n"
    scenario.write_text(text)
    assert run(instance, scenarios=[str(scenario)]).success
    again = run(instance, scenarios=[str(scenario)])
    assert hits(again)["guided_plans"] is True
    scenario.write_text(text.replace("goal: [11, 11]", "goal: [10, 11]"))
    edited = run(instance, scenarios=[str(scenario)])
    assert hits(edited)["guided_plans"] is False
    plans = load_latest(instance, "guided_plans")
    assert set(plans.scenario) == {"mine"}
    assert plans[plans.agent == 0].goal_x.iloc[0] == 11.0  # 10 + the 1 m offset


def test_the_strict_success_check_holds_each_scenario_to_its_share():
    import pandas as pd

    from pipeline.assets.planning import StrictSuccessCheckConfig, strict_success_plans

    # paper: 19 of 20 plans pass (95 %), one fails by a wall though free by centre; team16: 9
    # of 10 (90 %), one by pair; the baseline's plans are free by centre and fail by pair.
    best = "collision_cost_profiled"
    rows = [("paper", best, r, True, r != 0, "" if r else "wall", 4) for r in range(20)]
    rows += [("team16", best, r, r != 0, r != 0, "" if r else "pair", 16) for r in range(10)]
    rows += [("paper", "baseline", r, True, False, "pair", 4) for r in range(10)]
    columns = ["scenario", "method", "repeat", "collision_free", "strict_success", "failure"]
    table = pd.DataFrame(rows, columns=[*columns, "n_robots"])
    check = strict_success_plans(StrictSuccessCheckConfig(), table)
    assert check.passed  # paper 0.95 >= 0.95, team16 0.9 >= 0.9; the baseline is reported
    meta = {k: v.value for k, v in check.metadata.items()}
    assert meta["strict_success"]["paper.baseline"] == 0.0
    assert meta["collision_free_by_centre"]["paper.baseline"] == 1.0
    assert meta["failures"]["paper.collision_cost_profiled"]["wall"] == 1
    low, high = meta["wilson95"]["paper.collision_cost_profiled"]
    assert low < 0.95 < high
    stricter = StrictSuccessCheckConfig(min_success={"paper": 0.95, "team16": 0.95})
    assert not strict_success_plans(stricter, table).passed
    with pytest.raises(Exception, match="min_success shares must be in"):
        StrictSuccessCheckConfig(min_success={"paper": 95.0})
