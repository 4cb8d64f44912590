"""Stages 8 to 10: value-guided planning of the scenario's robots and the interference metrics."""

from typing import ClassVar

import dagster as dg
import numpy as np
import pydantic
from pydantic import Field

from mrdiff.critics.joint import critic_from_state
from mrdiff.diffusion.model import from_checkpoint
from mrdiff.evaluation.metrics import RHO_AGENT
from mrdiff.evaluation.plans import (
    evaluate_plans,
    guidance_verdict,
    joint_positions,
    success_rates,
    summarise,
)
from mrdiff.evaluation.reports import metric_summary_markdown, metric_summary_numbers
from mrdiff.evaluation.success import FAILURE_REASONS
from mrdiff.planning.methods import BEST_METHOD, METHODS, Method, PlanningConfig
from mrdiff.planning.planner import plan_scenarios
from mrdiff.plots.charts import plot_nearest_neighbour, plot_rates, plot_success_by_team
from mrdiff.plots.maps import plot_joint_plans
from mrdiff.scenarios.scenario import ScenarioError
from pipeline.assets.coordination import mappo_critic
from pipeline.assets.diffusion import diffusion_checkpoint
from pipeline.defaults import config_type, library_config
from pipeline.edge import (
    ConfigFieldError,
    EdgeConfig,
    checked_scenarios,
    maze_digest,
)
from pipeline.stage import StageResult, materialize
from pipeline.storage import load_upstream
from pipeline.tracking import MlflowTracking

GROUP = "planning"


# The criterion and the car's measured limits are the strict criterion's, one for every stage;
# the re-timing kind is each method's own.
NOT_KNOBS = ["criterion", "retiming.kind", "retiming.limits", "torch_threads"]


class GuidedPlansConfig(library_config(PlanningConfig, exclude=NOT_KNOBS, base=EdgeConfig)):
    """guided_plans: baseline and value-guided plans of the scenarios; every field and default
    but `scenarios` is PlanningConfig's (`guidance`: the guide terms, `retiming`: the
    re-timing of the re-timed methods)."""

    OP: ClassVar[str] = "guided_plans"

    scenarios: list[str] = Field(
        ["paper", "team8", "team16"],
        min_length=1,
        description="Shipped scenario names or paths of scenario YAML files; teams other "
        "than 4 robots need mappo_critic's `critic: set`.",
    )


@dg.asset(
    code_version="5",  # 5: plans that are not collision-free sampled again (attempts)
    owners=["team:mrdiff"],
    group_name=GROUP,
    kinds={"pytorch", "parquet", "mlflow"},
    deps=[diffusion_checkpoint, mappo_critic],
    description="Decentralised plans of every robot of each scenario from the shared diffusion "
    "model: baseline, value-guided (Algorithm 1) and value + wall-clearance guided.",
)
def guided_plans(
    context: dg.AssetExecutionContext, config: GuidedPlansConfig, mlflow: MlflowTracking
) -> dg.Output:
    library_config = config.library(config.to_library)  # before anything is loaded
    scenarios, mazes = checked_scenarios(
        config.scenarios, op=config.OP, methods=library_config.methods
    )
    # The cache key must change when a scenario or maze *file* changes, not only its path.
    resolved = {
        "scenario_definitions": [s.definition() for s in scenarios],
        "maze_digests": {name: maze_digest(maze) for name, maze in mazes.items()},
    }

    def compute(log):
        model = from_checkpoint(load_upstream(context, "diffusion_checkpoint"))
        critic = critic_from_state(load_upstream(context, "mappo_critic"))
        done = []

        def progress(method: str, seconds: float) -> None:
            done.append(method)
            log(len(done), {"plans_done": len(done), "plan_seconds": seconds})

        try:
            plans = plan_scenarios(model, critic, scenarios, library_config, mazes, progress)
        except ScenarioError as exc:  # raised by the checks, before the first plan
            raise ConfigFieldError(f"{config.OP}.config.scenarios: {exc}") from None
        seconds = plans.groupby("method").plan_seconds.mean().to_dict()
        log(0, {f"plan_seconds_{m}": s for m, s in seconds.items()})
        figures = {}
        for scenario in scenarios:
            joint = joint_positions(plans[(plans.scenario == scenario.name) & (plans.repeat == 0)])
            panels = {method: joint[(scenario.name, method, 0)] for method in config.methods}
            figures[f"trajectories_{scenario.name}"] = plot_joint_plans(
                mazes[scenario.name],
                panels,
                scenario.goals(),
                title=f"scenario {scenario.name!r}, repeat 0: the same initial noise per method",
            )
            figures[f"nearest_neighbour_{scenario.name}"] = plot_nearest_neighbour(
                panels,
                threshold=RHO_AGENT,
                title=f"scenario {scenario.name!r}, repeat 0: each robot's nearest other robot",
            )
        metadata = {
            "rows": len(plans),
            "scenarios": [s.name for s in scenarios],
            "n_robots": [s.n_robots for s in scenarios],
            **{f"plan_seconds_{m}": s for m, s in seconds.items()},
        }
        return StageResult(value=plans, metadata=metadata, figures=figures)

    params = {**config.model_dump(), **resolved}
    return materialize(context, mlflow, config=params, compute=compute)


@dg.asset(
    code_version="6",  # 6: the team-size figure counts by the strict criterion
    owners=["team:mrdiff"],
    group_name=GROUP,
    kinds={"parquet", "mlflow"},
    deps=[guided_plans],
    description="R_agent, R_obs, goal error, separation, path length and plan time per "
    "scenario, method and repeat, with the summary against the baseline.",
)
def metric_table(context: dg.AssetExecutionContext, mlflow: MlflowTracking) -> dg.Output:
    def compute(log):
        metrics = evaluate_plans(load_upstream(context, "guided_plans"))
        summary = summarise(metrics)
        flat = metric_summary_numbers(summary)
        log(0, {k: v for k, v in flat.items() if np.isfinite(v)})
        figures = {
            f"rates_{name}": plot_rates(
                summary[summary.scenario == name], title=f"scenario {name!r}: mean +- std"
            )
            for name in summary.scenario.unique()
        }
        figures["success_by_team"] = plot_success_by_team(
            summary,
            title="joint plans passing the strict criterion (95 % Wilson)",
            columns=("strict_success", "strict_low", "strict_high"),
            ylabel="strict successes (%)",
        )
        return StageResult(
            value=metrics,
            metadata=flat,
            figures=figures,
            tables={"summary": metric_summary_markdown(summary)},
        )

    return materialize(context, mlflow, config={}, compute=compute)


class InterferenceCheckConfig(EdgeConfig):
    OP: ClassVar[str] = "metric_table_guidance_reduces_interference"

    min_reduction: float = Field(
        13.6,
        ge=-100,
        le=100,
        description="Points by which each checked method must lower R_agent (the paper's "
        "delta); negative: the check only reports.",
    )
    methods: list[str] = Field(
        ["guided", "guided_clearance"],
        min_length=1,
        description=f"Guided methods the check holds to min_reduction, of {METHODS[1:]}; "
        "those guided_plans did not run are skipped.",
    )
    outside_noise: bool = Field(
        True,
        description="Also require the 95 % paired bootstrap interval of each drop to lie "
        "below 0 (the drop is outside the repeats' noise).",
    )

    @pydantic.field_validator("methods")
    @classmethod
    def _guided_methods(cls, methods: list[str]) -> list[str]:
        unknown = [m for m in methods if m not in METHODS[1:]]
        if unknown:
            raise ValueError(f"unknown guided methods {unknown}; accepted: {list(METHODS[1:])}")
        return methods


@dg.asset_check(asset=metric_table, name="guidance_reduces_interference")
def guidance_reduces_interference(
    config: InterferenceCheckConfig, metric_table
) -> dg.AssetCheckResult:
    """On every scenario, each checked guided method lowers the mean R_agent below the
    baseline by min_reduction, its paired interval below 0 when outside_noise is set."""
    passed, metadata = guidance_verdict(
        summarise(metric_table), config.methods, config.min_reduction, config.outside_noise
    )
    return dg.AssetCheckResult(passed=passed, metadata=metadata)


class StrictSuccessCheckConfig(EdgeConfig):
    OP: ClassVar[str] = "metric_table_strict_success"

    min_success: dict[str, float] = Field(
        {"paper": 0.95, "team8": 0.95, "team16": 0.90},
        description="Least share of joint plans passing the strict criterion (pairs, walls by "
        "body, the car's limits, goal, time) per scenario name.",
    )
    default_min_success: float = Field(
        0.95, ge=0, le=1, description="The least share for scenarios min_success does not name."
    )
    methods: config_type(tuple[Method, ...]) = Field(
        [BEST_METHOD],
        min_length=1,
        description=f"Methods the check holds to it, of {METHODS}; those guided_plans did not "
        "run are skipped.",
    )

    @pydantic.field_validator("min_success")
    @classmethod
    def _shares(cls, shares: dict[str, float]) -> dict[str, float]:
        bad = {name: share for name, share in shares.items() if not 0 <= share <= 1}
        if bad:
            raise ValueError(f"min_success shares must be in [0, 1], got {bad}")
        return shares


@dg.asset_check(asset=metric_table, name="strict_success")
def strict_success_plans(config: StrictSuccessCheckConfig, metric_table) -> dg.AssetCheckResult:
    """On every scenario, each checked method's share of joint plans that pass the strict
    criterion (`mrdiff.evaluation.success`) is at least that scenario's min_success. The
    share collision-free by the robots' centres is reported beside it."""
    rates = success_rates(metric_table)
    checked = rates[rates.method.isin(config.methods)]
    needed = checked.scenario.map(config.min_success).fillna(config.default_min_success)

    def per_plan(column: str) -> dict:
        return {f"{r.scenario}.{r.method}": float(getattr(r, column)) for r in rates.itertuples()}

    failures = {
        f"{r.scenario}.{r.method}": {
            reason: int(getattr(r, f"failed_{reason}")) for reason in FAILURE_REASONS
        }
        for r in rates.itertuples()
    }
    return dg.AssetCheckResult(
        passed=bool(len(checked)) and bool((checked.strict_success >= needed).all()),
        metadata={
            "strict_success": per_plan("strict_success"),
            "wilson95": {
                f"{r.scenario}.{r.method}": [float(r.strict_low), float(r.strict_high)]
                for r in rates.itertuples()
            },
            "failures": failures,
            "collision_free_by_centre": per_plan("success"),
            "first_sample_collision_free_by_centre": per_plan("first_success"),
            "min_success": {**config.min_success, "other": config.default_min_success},
            "methods": config.methods,
        },
    )
