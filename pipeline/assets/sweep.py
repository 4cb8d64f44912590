"""The lambda sweep on the validation scenarios: one static partition per lambda, aggregated.

`lambda_sweep` plans the validation scenarios (never `paper`) with value guidance at its
partition's lambda (lambda = 0 is the baseline, bit for bit, from the same noise) and stores
the metric rows; `lambda_sweep_summary` reads the latest materialisation of every partition,
tabulates R_agent and R_obs against lambda and picks lambda by the criterion of
docs/decisions.md. The partitions are independent runs, so they run in parallel
(`python -m pipeline.sweeps`, or a backfill in the UI).
"""

import dataclasses
from pathlib import Path
from typing import ClassVar

import dagster as dg
import pandas as pd
from pydantic import Field

from mrdiff.critics.joint import critic_from_state
from mrdiff.diffusion.model import from_checkpoint
from mrdiff.evaluation.plans import choose_guidance_scale, evaluate_plans
from mrdiff.evaluation.plans import sweep_summary as summarise_sweep
from mrdiff.evaluation.reports import sweep_markdown
from mrdiff.guidance import GuidanceConfig
from mrdiff.planning.methods import PlanningConfig
from mrdiff.planning.planner import plan_scenarios
from mrdiff.plots.charts import plot_sweep
from mrdiff.scenarios.scenario import TEST_SCENARIOS, ScenarioError
from pipeline.defaults import library_config, library_field
from pipeline.edge import (
    ConfigFieldError,
    EdgeConfig,
    checked_scenarios,
    field_error,
    maze_digest,
)
from pipeline.stage import StageResult, materialize
from pipeline.storage import StoreError, load_upstream, read_entry
from pipeline.tracking import MlflowTracking

GROUP = "sweeps"
# Every lambda of the sweep in docs/results.md; 0 is the baseline the deltas refer to.
# The small ones are the clean space's (a shift of the clean plan), the large ones the noisy
# space's (scaled by Sigma_t, ~1e-4 late in sampling).
LAMBDAS = dg.StaticPartitionsDefinition(
    ["0", "0.002", "0.005", "0.01", "0.02", "0.05", "0.1", "1", "10", "100"]
)

# The sweep's inputs live in the `pipeline` code location; here they are referenced.
UPSTREAM = [dg.AssetSpec("diffusion_checkpoint"), dg.AssetSpec("mappo_critic")]


SweepGuidance = library_config(GuidanceConfig, exclude=["scale"], name="SweepGuidance")
"""The guide of the sweep: GuidanceConfig's fields but the scale."""


class LambdaSweepConfig(EdgeConfig):
    """lambda_sweep: settings shared by every lambda partition."""

    OP: ClassVar[str] = "lambda_sweep"

    scenarios: list[str] = Field(
        ["ring", "convoy", "convoy8", "convoy16"],
        min_length=1,
        description="Validation scenarios (names or YAML paths), never a test scenario "
        "(paper, team8, team16); lambda is chosen over all of them, every team size at once.",
    )
    guidance: SweepGuidance = Field(
        default_factory=SweepGuidance,
        description="The value guide's settings but its scale lambda, which is the "
        "partition's (`GuidanceConfig`; its other guide terms are off by default).",
    )
    repeats: int = library_field(PlanningConfig, "repeats", ge=1)
    seed: int = Field(1, ge=0, description="Seed of the shared noise (the same for every lambda).")
    torch_threads: int = Field(
        1,
        ge=1,
        description="Torch threads of each partition's run. Partitions run side by side, one "
        "per core; more threads than cores in all slows every run several times over.",
    )


@dg.asset(
    code_version="3",  # 3: the guidance space (clean or noisy)
    group_name=GROUP,
    partitions_def=LAMBDAS,
    kinds={"pytorch", "parquet", "mlflow"},
    owners=["team:mrdiff"],
    deps=UPSTREAM,
    description="Metric rows (R_agent, R_obs, ...) of the validation scenarios planned with "
    "value guidance at this partition's lambda; lambda 0 is the baseline.",
)
def lambda_sweep(
    context: dg.AssetExecutionContext, config: LambdaSweepConfig, mlflow: MlflowTracking
) -> dg.Output:
    scale = float(context.partition_key)
    scenarios, mazes = checked_scenarios(config.scenarios, op="lambda_sweep", field="scenarios")
    for entry, scenario in zip(config.scenarios, scenarios, strict=True):
        if scenario.name in TEST_SCENARIOS:
            accepted = (
                "guidance is chosen on validation scenarios (e.g. 'ring', 'convoy', "
                f"'convoy8', 'convoy16'), never on a test scenario {list(TEST_SCENARIOS)}"
            )
            raise field_error("lambda_sweep", "scenarios", entry, accepted)
    planning = config.library(
        lambda: PlanningConfig(
            methods=("guided",),
            repeats=config.repeats,
            guidance=dataclasses.replace(config.guidance.to_library(), scale=scale),
            seed=config.seed,
            torch_threads=config.torch_threads,
        )
    )

    def compute(log):
        model = from_checkpoint(load_upstream(context, "diffusion_checkpoint"))
        critic = critic_from_state(load_upstream(context, "mappo_critic"))
        try:
            plans = plan_scenarios(model, critic, scenarios, planning, mazes)
        except ScenarioError as exc:  # raised by the checks, before the first plan
            raise ConfigFieldError(f"{config.OP}.config.scenarios: {exc}") from None
        metrics = evaluate_plans(plans).assign(guidance_scale=scale)
        means = metrics.groupby("scenario")[["r_agent", "r_obs", "plan_seconds"]].mean()
        flat = {f"{s}.{k}_mean": float(v) for s, row in means.iterrows() for k, v in row.items()}
        log(0, flat)
        return StageResult(value=metrics, metadata={**flat, "settings": settings})

    # What every partition of one sweep must share (the summary checks it; threads do not
    # change the plans' meaning).
    settings = {
        **config.model_dump(exclude={"torch_threads"}),
        "scenario_definitions": [s.definition() for s in scenarios],
        "maze_digests": {name: maze_digest(maze) for name, maze in mazes.items()},
    }
    # The partition's lambda is part of the config, hence of the cache key.
    params = {**settings, "torch_threads": config.torch_threads, "guidance_scale": scale}
    return materialize(context, mlflow, config=params, compute=compute)


@dataclasses.dataclass(frozen=True)
class PartitionEntry:
    """A lambda_sweep partition's latest materialisation."""

    version: str
    path: Path
    settings: dict


def latest_partitions(instance: dg.DagsterInstance) -> dict[str, PartitionEntry]:
    """partition -> its latest materialisation, for the partitions materialised so far."""
    out = {}
    for partition in LAMBDAS.get_partition_keys():
        records = instance.fetch_materializations(
            dg.AssetRecordsFilter(asset_key=lambda_sweep.key, asset_partitions=[partition]),
            limit=1,
        ).records
        if records:
            mat = records[0].asset_materialization
            out[partition] = PartitionEntry(
                mat.tags["dagster/data_version"],
                Path(mat.metadata["path"].value),
                mat.metadata["settings"].value,
            )
    return out


def check_one_sweep(partitions: dict[str, PartitionEntry]) -> None:
    """Every partition was planned with the baseline's settings, or StoreError naming them."""
    if "0" not in partitions:
        raise StoreError(
            "lambda_sweep partition '0' (the baseline) has never been materialised; "
            "run `python -m pipeline.sweeps` or materialise that partition first"
        )
    reference = partitions["0"].settings
    odd = sorted((p for p, e in partitions.items() if e.settings != reference), key=float)
    if odd:
        raise StoreError(
            f"lambda_sweep partitions {odd} were planned with other settings than partition "
            f"'0' ({reference['scenarios']!r}, repeats {reference['repeats']}, seed "
            f"{reference['seed']}); rerun them with the same config: "
            f"python -m pipeline.sweeps --partitions {','.join(odd)} -c <the sweep's config>"
        )


class SweepSummaryConfig(EdgeConfig):
    OP: ClassVar[str] = "lambda_sweep_summary"

    max_obs_rise: float = Field(
        3.0, ge=0, description="Largest R_obs rise (points) the chosen lambda may cost."
    )


@dg.asset(
    code_version="2",  # 2: one curve per validation scenario
    group_name=GROUP,
    kinds={"parquet", "mlflow"},
    owners=["team:mrdiff"],
    deps=[lambda_sweep],
    description="R_agent and R_obs against lambda over every materialised partition of "
    "lambda_sweep, with the lambda the selection criterion picks.",
)
def lambda_sweep_summary(
    context: dg.AssetExecutionContext, config: SweepSummaryConfig, mlflow: MlflowTracking
) -> dg.Output:
    partitions = latest_partitions(context.instance)
    check_one_sweep(partitions)  # before compute: a mixed sweep would compare unlike plans

    def compute(log):
        metrics = pd.concat(
            [
                read_entry(e.path, asset="lambda_sweep", expected_version=e.version)
                for e in partitions.values()
            ],
            ignore_index=True,
        )
        summary = summarise_sweep(metrics)
        chosen = choose_guidance_scale(summary, max_obs_rise=config.max_obs_rise)
        for scenario, rows in summary.groupby("scenario"):  # one curve per scenario
            for step, row in enumerate(rows.itertuples()):
                log(
                    step,
                    {
                        f"{scenario}.lambda": row.guidance_scale,
                        f"{scenario}.r_agent_mean": row.r_agent_mean,
                        f"{scenario}.r_obs_mean": row.r_obs_mean,
                    },
                )
        names = ", ".join(repr(s) for s in summary.scenario.unique())
        title = f"scenarios {names}: rates against lambda, mean +- std"
        figure = plot_sweep(summary, chosen=chosen, title=title)
        return StageResult(
            value=summary,
            metadata={"chosen_lambda": chosen, "lambdas": sorted(partitions, key=float)},
            figures={"rates_vs_lambda": figure},
            tables={"sweep": sweep_markdown(summary, chosen)},
        )

    # Every partition's version is an input, not only the latest event's.
    versions = {partition: entry.version for partition, entry in sorted(partitions.items())}
    params = {**config.model_dump(), "partition_versions": versions}
    return materialize(context, mlflow, config=params, compute=compute)
