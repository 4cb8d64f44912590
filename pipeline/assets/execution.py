"""Executing the plans: every robot's plan driven by its car in MuJoCo, and the execution
metrics beside the planning ones."""

import tempfile
import time
import warnings
from pathlib import Path
from typing import ClassVar

import dagster as dg
import numpy as np
import pandas as pd
from pydantic import Field

from mrdiff.evaluation.execution import (
    ExecutionConfig,
    check_plan_table,
    execute_plans,
    execution_metrics,
    execution_summary,
    judge_runs,
)
from mrdiff.evaluation.reports import execution_summary_markdown, execution_summary_numbers
from mrdiff.maze import load_maze
from mrdiff.planning.methods import BEST_METHOD
from mrdiff.plots.runs import execution_gif, plot_planned_executed, plot_planned_vs_executed
from pipeline.assets.planning import guided_plans, metric_table
from pipeline.defaults import library_config
from pipeline.edge import EdgeConfig
from pipeline.stage import StageResult, materialize
from pipeline.storage import load_upstream
from pipeline.tracking import MlflowTracking

GROUP = "execution"


class ExecutedPlansConfig(library_config(ExecutionConfig, base=EdgeConfig)):
    """executed_plans: the cars that drive the plans; every field and default but the GIF's
    is ExecutionConfig's (`follower`: the pure-pursuit gains, `sim`: MuJoCo's timing)."""

    OP: ClassVar[str] = "executed_plans"

    gif_stride: int = Field(2, ge=1, description="One GIF frame every this many plan states.")
    gif_scenario: str = Field(
        "team16", description="Scenario of the GIF's joint run (the first one if it has none)."
    )
    gif_method: str = Field(
        BEST_METHOD,
        description="Method of the GIF's joint run (the first one if the scenario has none).",
    )


def _joint(executed: pd.DataFrame, scenario: str, method: str, repeat: int):
    """planned, executed [N, H, 2], yaw [N, H], any contact [N, H] of one joint run."""
    rows = executed[
        (executed.scenario == scenario) & (executed.method == method) & (executed.repeat == repeat)
    ].sort_values(["agent", "t"])
    n, horizon = rows.agent.nunique(), rows.t.nunique()
    planned = rows[["plan_x", "plan_y"]].to_numpy(float).reshape(n, horizon, 2)
    positions = rows[["x", "y"]].to_numpy(float).reshape(n, horizon, 2)
    yaw = rows.yaw.to_numpy(float).reshape(n, horizon)
    contact = (rows.car_contact | rows.wall_contact).to_numpy().reshape(n, horizon)
    return planned, positions, yaw, contact


def _method_means(metrics: pd.DataFrame) -> dict[str, float]:
    columns = ["tracking_error_mean_m", "goal_reach_pct", "car_contact_pct", "wall_contact_pct"]
    means = metrics.groupby(["scenario", "method"])[columns].mean()
    return {f"{s}.{m}.{c}": float(v) for (s, m), row in means.iterrows() for c, v in row.items()}


def _path_figures(executed: pd.DataFrame, metrics: pd.DataFrame) -> dict:
    """Per scenario, planned against executed paths of its first repeat, a panel a method."""
    figures = {}
    for scenario in metrics.scenario.unique():
        rows = metrics[metrics.scenario == scenario]
        maze = load_maze(executed[executed.scenario == scenario].maze.iloc[0])
        repeat = int(rows.repeat.min())
        panels = {}
        for method in rows.method.unique():
            planned, positions, _, contact = _joint(executed, scenario, method, repeat)
            panels[method] = (planned, positions, contact)
        figures[f"executed_{scenario}"] = plot_planned_executed(
            maze, panels, title=f"scenario {scenario!r}, repeat {repeat}: planned vs executed"
        )
    return figures


@dg.asset(
    code_version="1",
    owners=["team:mrdiff"],
    group_name=GROUP,
    kinds={"mujoco", "parquet", "mlflow"},
    deps=[guided_plans],
    description="Every plan of guided_plans driven by its car (pure pursuit + a speed loop on "
    "the plan's timing), all cars of a joint plan in one MuJoCo world with its maze: executed "
    "poses, tracking error, car-car and car-wall contacts per timestep.",
)
def executed_plans(
    context: dg.AssetExecutionContext, config: ExecutedPlansConfig, mlflow: MlflowTracking
) -> dg.Output:
    library_config = config.library(config.to_library)
    gifs: dict[str, bytes] = {}

    def compute(log):
        plans = load_upstream(context, "guided_plans")
        check_plan_table(plans)  # a clear error before any world is built
        begin = time.perf_counter()
        executed = execute_plans(plans, library_config)
        seconds = time.perf_counter() - begin
        metrics = execution_metrics(executed)
        means = _method_means(metrics)
        log(0, {"execution_seconds": seconds, **means})
        context.log.info(f"executed {len(metrics)} joint plans in {seconds:.1f} s")
        figures = _path_figures(executed, metrics)
        # The GIF shows repeat 0 of the configured scenario and method, else the first run.
        wanted = metrics[
            (metrics.scenario == config.gif_scenario) & (metrics.method == config.gif_method)
        ]
        scenario, method, repeat = (wanted if len(wanted) else metrics).iloc[0][
            ["scenario", "method", "repeat"]
        ]
        name = f"execution_{scenario}_{method}_r{int(repeat)}.gif"
        planned, positions, yaw, contact = _joint(executed, scenario, method, int(repeat))
        gifs[name] = execution_gif(
            load_maze(executed[executed.scenario == scenario].maze.iloc[0]),
            planned,
            positions,
            yaw,
            contact,
            dt=library_config.sim.control_period,
            stride=config.gif_stride,
            title=f"{scenario} {method} r{int(repeat)}",
        )
        metadata = {
            "rows": len(executed),
            "joint_runs": len(metrics),
            "execution_seconds": seconds,
            "gif_artifact": f"figures/{name}",
            **means,
        }
        return StageResult(value=executed, metadata=metadata, figures=figures)

    output = materialize(context, mlflow, config=config.model_dump(), compute=compute)
    return _with_gif_link(output, mlflow, gifs)


def _with_gif_link(output: dg.Output, mlflow: MlflowTracking, gifs: dict[str, bytes]):
    """Log the GIF of a computed run to its MLflow run's figures/ (materialize logs PNGs
    only) and link it, computed or replayed, from the Dagster metadata."""
    artifact = output.metadata.get("gif_artifact")
    source = output.metadata.get("mlflow_source_run_id")
    if artifact is None or source is None:
        return output
    client, _ = mlflow.connect()
    for name, data in gifs.items():
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / name
            path.write_bytes(data)
            client.log_artifact(source.value, str(path), "figures")
    uri = f"{client.get_run(source.value).info.artifact_uri}/{artifact.value}"
    link = (
        dg.MetadataValue.path(uri.removeprefix("file://"))
        if uri.startswith(("file://", "/"))
        else dg.MetadataValue.url(uri)
    )
    metadata = {**output.metadata, "gif": link}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dg.BetaWarning)
        return dg.Output(output.value, data_version=output.data_version, metadata=metadata)


@dg.asset(
    code_version="2",
    owners=["team:mrdiff"],
    group_name=GROUP,
    kinds={"parquet", "mlflow"},
    deps=[executed_plans, metric_table],
    description="Execution metrics per scenario, method and repeat (executed R_agent and R_obs, "
    "contact shares, goal reach, tracking error, flips) beside the planned R_agent and R_obs; "
    "the summary compares planned and executed per method.",
)
def execution_table(context: dg.AssetExecutionContext, mlflow: MlflowTracking) -> dg.Output:
    def compute(log):
        executed = execution_metrics(load_upstream(context, "executed_plans"))
        planned = load_upstream(context, "metric_table")[
            ["scenario", "method", "repeat", "r_agent", "r_obs"]
        ].rename(columns={"r_agent": "r_agent_planned", "r_obs": "r_obs_planned"})
        planned["repeat"] = planned["repeat"].astype(int)
        table = executed.merge(planned, on=["scenario", "method", "repeat"], how="left")
        summary = execution_summary(table)
        flat = execution_summary_numbers(summary)
        log(0, {k: v for k, v in flat.items() if np.isfinite(v)})
        figures = {
            f"execution_{name}": plot_planned_vs_executed(
                summary[summary.scenario == name], title=f"scenario {name!r}: mean +- std"
            )
            for name in summary.scenario.unique()
        }
        return StageResult(
            value=table,
            metadata={k: v for k, v in flat.items() if np.isfinite(v)},
            figures=figures,
            tables={"summary": execution_summary_markdown(summary)},
        )

    return materialize(context, mlflow, config={}, compute=compute)


class TrackingCheckConfig(EdgeConfig):
    OP: ClassVar[str] = "executed_plans_tracking_error"

    max_mean_error: float = Field(
        0.3, ge=0, description="Largest mean tracking error (m) of a checked method's runs."
    )
    methods: list[str] = Field([BEST_METHOD], description="Methods the check holds to it.")


@dg.asset_check(asset=executed_plans, name="tracking_error")
def executed_tracking_error(config: TrackingCheckConfig, executed_plans) -> dg.AssetCheckResult:
    """The checked methods' cars stay on average within max_mean_error of their plans."""
    errors = executed_plans.groupby("method").tracking_error_m.mean().to_dict()
    checked = {m: float(e) for m, e in errors.items() if m in config.methods}
    return dg.AssetCheckResult(
        passed=bool(checked) and all(e <= config.max_mean_error for e in checked.values()),
        metadata={
            "mean_tracking_error_m": {m: float(e) for m, e in errors.items()},
            "max_mean_error": config.max_mean_error,
            "methods": config.methods,
        },
    )


class GoalReachCheckConfig(EdgeConfig):
    OP: ClassVar[str] = "executed_plans_goal_reach"

    min_share: float = Field(
        0.95, ge=0, le=1, description="Least share of a checked method's robots at their goal."
    )
    methods: list[str] = Field([BEST_METHOD], description="Methods the check holds to it.")


@dg.asset_check(asset=executed_plans, name="goal_reach")
def executed_goal_reach(config: GoalReachCheckConfig, executed_plans) -> dg.AssetCheckResult:
    """At the last timestep, at least min_share of each checked method's robots are within
    executed_plans' goal_radius of their goal."""
    keys = ["scenario", "method", "repeat", "agent"]
    last = executed_plans.sort_values("t").groupby(keys).tail(1)
    shares = last.groupby("method").at_goal.mean().to_dict()
    checked = {m: float(s) for m, s in shares.items() if m in config.methods}
    return dg.AssetCheckResult(
        passed=bool(checked) and all(s >= config.min_share for s in checked.values()),
        metadata={
            "goal_share": {m: float(s) for m, s in shares.items()},
            "min_share": config.min_share,
            "methods": config.methods,
        },
    )


class CleanRunsCheckConfig(EdgeConfig):
    OP: ClassVar[str] = "executed_plans_clean_runs"

    min_share: float = Field(
        0.95,
        ge=0,
        le=1,
        description="Least share of a checked method's joint runs, on every scenario, with no "
        "car-car and no car-wall contact at any time and every car at its goal at the end.",
    )
    methods: list[str] = Field([BEST_METHOD], description="Methods the check holds to it.")


@dg.asset_check(asset=executed_plans, name="clean_runs")
def executed_clean_runs(config: CleanRunsCheckConfig, executed_plans) -> dg.AssetCheckResult:
    """On every scenario, the checked methods' joint runs are clean (no car touched another
    car or a wall at any time, every car at its goal at the last timestep) in at least
    min_share of the runs. The contact shares of robot-timesteps are reported beside it."""
    runs = judge_runs(executed_plans)
    by = runs.groupby(["scenario", "method"])

    def named(series: pd.Series) -> dict:
        return {f"{scenario}.{method}": float(v) for (scenario, method), v in series.items()}

    clean = by.clean.mean()
    checked = clean[clean.index.get_level_values("method").isin(config.methods)]
    touched = runs.assign(car=runs.car_contact_share > 0, wall=runs.wall_contact_share > 0)
    touched = touched.groupby(["scenario", "method"])
    return dg.AssetCheckResult(
        passed=bool(len(checked)) and bool((checked >= config.min_share).all()),
        metadata={
            "clean_share": named(clean),
            "runs": named(by.clean.size()),
            "runs_with_car_contact": named(touched.car.mean()),
            "runs_with_wall_contact": named(touched.wall.mean()),
            # Every run of a scenario and method has the same robots and timesteps.
            "car_contact_share_of_robot_steps": named(by.car_contact_share.mean()),
            "wall_contact_share_of_robot_steps": named(by.wall_contact_share.mean()),
            "min_share": config.min_share,
            "methods": config.methods,
        },
    )
