"""Per-robot problem sets, planned by our model planner and the classical grid planner side by
side: one static partition per set of configs/problems.yaml ("validation.random8", ...).

`problem_plans` draws its partition's problems (`mrdiff.scenarios.problem_sets`) and plans
them with both planners (`mrdiff.coordination.compare`); `problem_table` judges each joint plan
by the strict criterion and summarises the set, planner by planner. Partitioned assets cannot
join the main location's `--select '*'`, so they live in their own location
(`pipeline.problem_sets`).
"""

import dataclasses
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
from pipeline.defaults import library_config, library_field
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


# One criterion judges both planners (its time limit is this stage's); the car's measured
# limits and each timing's kind are the planners' own.
PLANNER_CONSTANTS = ["criterion", "retiming.kind", "retiming.limits"]
ModelPlannerFields = library_config(
    ModelPlannerConfig, exclude=PLANNER_CONSTANTS, name="ModelPlannerFields"
)
GridPlannerFields = library_config(
    GridPlannerConfig, exclude=PLANNER_CONSTANTS, name="GridPlannerFields"
)


class ProblemPlansConfig(EdgeConfig):
    OP: ClassVar[str] = "problem_plans"

    count: int = Field(
        0, ge=0, description="Plan the first COUNT problems of the set (0: all of them)."
    )
    time_limit: float = library_field(SuccessCriterion, "time_limit", gt=0)
    model: ModelPlannerFields = Field(
        default_factory=ModelPlannerFields,
        description="Our planner over the diffusion model (`ModelPlannerConfig`).",
    )
    grid: GridPlannerFields = Field(
        default_factory=GridPlannerFields,
        description="The classical planner on an occupancy grid (`GridPlannerConfig`).",
    )
    horizon: int = Field(
        0,
        ge=0,
        description="States of both planners' joint plans (0: the diffusion model's horizon); "
        "a longer one leaves the robots time to wait for each other.",
    )
    seed: int = Field(0, ge=0, description="Seed of the model planner's noise.")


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
        lambda: dataclasses.replace(config.model.to_library(), criterion=criterion)
    )
    grid_config = config.library(
        lambda: dataclasses.replace(config.grid.to_library(), criterion=criterion)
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
