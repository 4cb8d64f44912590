"""Per-robot problem sets, planned by our model planner and the classical grid planner side by
side: one static partition per set of configs/problems.yaml ("validation.random8", ...).

`problem_plans` draws its partition's problems (`mrdiff.scenarios.problem_sets`) and plans
them with both planners (`mrdiff.coordination.compare`); `problem_table` judges each joint plan
by the strict criterion and summarises the set, planner by planner. Partitioned assets cannot
join the main location's `--select '*'`, so they live in their own location
(`pipeline.problem_sets`).
"""

from pathlib import Path
from typing import ClassVar

import dagster as dg
import yaml
from pydantic import Field

from mrdiff.coordination.compare import (
    car_plan_table,
    judge_plans,
    plan_side_by_side,
    problem_summary,
)
from mrdiff.coordination.grid_planner import GridPlannerConfig
from mrdiff.coordination.per_robot import ModelPlannerConfig
from mrdiff.diffusion.model import from_checkpoint
from mrdiff.evaluation.execution import joint_runs
from mrdiff.evaluation.reports import problem_summary_markdown, problem_summary_numbers
from mrdiff.evaluation.success import SuccessCriterion
from mrdiff.maze import load_maze
from mrdiff.scenarios.problem_sets import problem_set, split_sets
from pipeline.defaults import library_field
from pipeline.edge import EdgeConfig, maze_digest
from pipeline.stage import StageResult, materialize
from pipeline.storage import load_upstream
from pipeline.tracking import MlflowTracking

GROUP = "problem_sets"
PROBLEMS_FILE = Path(__file__).resolve().parents[2] / "configs" / "problems.yaml"
SPLITS: dict = yaml.safe_load(PROBLEMS_FILE.read_text())
SETS = {
    f"{split}.{config.name}": config for split, raw in SPLITS.items() for config in split_sets(raw)
}
PROBLEM_SETS = dg.StaticPartitionsDefinition(list(SETS))
UPSTREAM = [dg.AssetSpec("diffusion_checkpoint")]


class ProblemPlansConfig(EdgeConfig):
    OP: ClassVar[str] = "problem_plans"

    count: int = Field(
        0, ge=0, description="Plan the first COUNT problems of the set (0: all of them)."
    )
    # Defaults and descriptions are the planners' configs' (pipeline/defaults.py).
    time_limit: float = library_field(SuccessCriterion, "time_limit", gt=0)
    rounds: int = library_field(ModelPlannerConfig, "rounds", ge=1)
    sampling_steps: int | None = library_field(ModelPlannerConfig, "sampling_steps", ge=1)
    separation_scale: float = library_field(ModelPlannerConfig, "separation_scale", ge=0)
    separation_margin: float = library_field(ModelPlannerConfig, "separation_margin", gt=0)
    lane_offset: float = library_field(ModelPlannerConfig, "lane_offset", ge=0)
    horizon: int = Field(
        0,
        ge=0,
        description="States of both planners' joint plans (0: the diffusion model's horizon); "
        "a longer one leaves the robots time to wait for each other.",
    )
    grid_solver: str = library_field(GridPlannerConfig, "solver")
    seed: int = Field(0, description="Seed of the model planner's noise.")


@dg.asset(
    code_version="2",
    group_name=GROUP,
    partitions_def=PROBLEM_SETS,
    kinds={"pytorch", "parquet", "mlflow"},
    owners=["team:mrdiff"],
    deps=UPSTREAM,
    description="Joint plans of the partition's per-robot problems by the model planner and "
    "the classical grid planner, with each plan's verdict.",
)
def problem_plans(
    context: dg.AssetExecutionContext, config: ProblemPlansConfig, mlflow: MlflowTracking
) -> dg.Output:
    problem_config = SETS[context.partition_key]
    maze = load_maze(problem_config.maze)
    problems = problem_set(problem_config, maze)[: config.count or None]
    criterion = config.library(lambda: SuccessCriterion(time_limit=config.time_limit))
    model_config = config.library(
        lambda: ModelPlannerConfig(
            rounds=config.rounds,
            sampling_steps=config.sampling_steps,
            separation_scale=config.separation_scale,
            separation_margin=config.separation_margin,
            lane_offset=config.lane_offset,
            criterion=criterion,
        )
    )
    grid_config = config.library(
        lambda: GridPlannerConfig(solver=config.grid_solver, criterion=criterion)
    )

    def compute(log):
        model = from_checkpoint(load_upstream(context, "diffusion_checkpoint"))
        plans = plan_side_by_side(
            model,
            problems,
            maze,
            model_config,
            grid_config,
            seed=config.seed,
            horizon=config.horizon or None,
        )
        summary = problem_summary(judge_plans(plans, maze, criterion))
        flat = {f"{r.planner}.success": float(r.success) for r in summary.itertuples()}
        log(0, flat)
        return StageResult(value=plans, metadata=flat)

    params = {
        **config.model_dump(),
        "problem_set": problem_config.__dict__,
        "problems": [p.definition() for p in problems],
        "maze_digest": maze_digest(maze),
    }
    return materialize(context, mlflow, config=params, compute=compute)


class ProblemTableConfig(EdgeConfig):
    OP: ClassVar[str] = "problem_table"

    time_limit: float = library_field(SuccessCriterion, "time_limit", gt=0)


@dg.asset(
    code_version="1",
    group_name=GROUP,
    partitions_def=PROBLEM_SETS,
    kinds={"parquet", "mlflow"},
    owners=["team:mrdiff"],
    deps=[problem_plans],
    description="Each planner's success on the partition's problems by the strict criterion "
    "(95 % Wilson interval), failures by reason, the time to a successful plan, and its "
    "plans driven by the cars (no contact, every car at rest at its goal 3 s on).",
)
def problem_table(
    context: dg.AssetExecutionContext, config: ProblemTableConfig, mlflow: MlflowTracking
) -> dg.Output:
    problem_config = SETS[context.partition_key]
    maze = load_maze(problem_config.maze)
    criterion = config.library(lambda: SuccessCriterion(time_limit=config.time_limit))

    def compute(log):
        plans = load_upstream(context, "problem_plans")
        verdicts = judge_plans(plans, maze, criterion)
        runs = joint_runs(car_plan_table(plans, problem_config.maze))
        verdicts = verdicts.merge(
            runs.rename(columns={"scenario": "problem", "method": "planner"}).drop(
                columns="repeat"
            ),
            on=["problem", "planner"],
            how="left",
        )
        summary = problem_summary(verdicts).assign(problem_set=context.partition_key)
        flat = problem_summary_numbers(summary)
        log(0, flat)
        return StageResult(
            value=verdicts, metadata=flat, tables={"summary": problem_summary_markdown(summary)}
        )

    params = {**config.model_dump(), "problem_set": context.partition_key}
    return materialize(context, mlflow, config=params, compute=compute)
