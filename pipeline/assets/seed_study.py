"""The seed study: the trained stages again per training seed, and the spread over seeds.

One dynamic partition per training seed ("0", "1", ...). In each partition,
`seed_study/diffusion_checkpoint` and `seed_study/mappo_critic` train with that seed (both
models' seeds; every other setting is the profile's), `seed_study/guided_plans` plans the
test scenarios with them and `seed_study/metric_table` measures the plans. Each of them is
its main-pipeline stage, the same body and code version, under the `seed_study/` prefix:
what differs is only the seed and where the values are stored. The shared upstream
`trajectories` comes from the main location.

`seed_study/summary` reads the latest metric table of every materialised seed and gives
each method's mean +- std over seeds of R_agent, R_obs, the drop against the baseline and
the collision-free rate, with the per-seed table and a figure per scenario. Partitions are
cached like every asset: adding seed 3 to a study of 0-2 computes seed 3 only.
"""

import dataclasses
from pathlib import Path

import dagster as dg
import pandas as pd

from mrdiff.evaluation.seeds import over_seeds, seed_rows, seed_study_markdown
from mrdiff.plots.charts import plot_seed_study
from pipeline.assets.coordination import MappoCriticConfig, mappo_critic
from pipeline.assets.diffusion import DiffusionStageConfig, diffusion_checkpoint
from pipeline.assets.planning import GuidedPlansConfig, guided_plans, metric_table
from pipeline.edge import field_error
from pipeline.seed_cluster import TRAINING_TAGS
from pipeline.stage import StageResult, materialize
from pipeline.storage import StoreError, read_entry, read_record
from pipeline.tracking import MlflowTracking

GROUP = "seed_study"
PREFIX = "seed_study"
SEEDS = dg.DynamicPartitionsDefinition(name="training_seed")
UPSTREAM = [dg.AssetSpec("trajectories")]
TRAINED = ("diffusion_checkpoint", "mappo_critic")
"""The stages whose `seed` the partition sets."""


def _body(stage: dg.AssetsDefinition):
    """The main stage's own function (its body, undecorated)."""
    return stage.op.compute_fn.decorated_fn


def _code_version(stage: dg.AssetsDefinition) -> str:
    return stage.code_versions_by_key[stage.key]


def _seed(context: dg.AssetExecutionContext) -> int:
    key = context.partition_key
    if not key.isdigit():
        raise field_error("seed_study", "partition", key, "a training seed, an integer >= 0")
    return int(key)


def _with_seed(config, seed: int, field: str = "seed"):
    """The stage's config with its training seed (the dotted ``field``) replaced, validated
    like any config."""
    values = config.model_dump()
    *parents, name = field.split(".")
    inner = values
    for parent in parents:
        inner = inner[parent]
    inner[name] = seed
    return type(config)(**values)


def _seeded_asset(stage: dg.AssetsDefinition, **kwargs):
    return dg.asset(
        key=[PREFIX, stage.key.path[-1]],
        code_version=_code_version(stage),
        group_name=GROUP,
        partitions_def=SEEDS,
        owners=["team:mrdiff"],
        **kwargs,
    )


@_seeded_asset(
    diffusion_checkpoint,
    deps=UPSTREAM,
    kinds={"pytorch", "mlflow"},
    op_tags=TRAINING_TAGS,
    description="The diffusion_checkpoint stage trained with this partition's seed (the "
    "profile's settings otherwise): weights, config, normaliser and held-out plan quality.",
)
def seed_diffusion_checkpoint(
    context: dg.AssetExecutionContext, config: DiffusionStageConfig, mlflow: MlflowTracking
) -> dg.Output:
    seeded = _with_seed(config, _seed(context))
    return _body(diffusion_checkpoint)(context, config=seeded, mlflow=mlflow)


@_seeded_asset(
    mappo_critic,
    kinds={"pytorch", "mlflow"},
    op_tags=TRAINING_TAGS,
    description="The mappo_critic stage trained with this partition's seed (the profile's "
    "settings otherwise): MAPPO's centralised critic, actor and formation curve.",
)
def seed_mappo_critic(
    context: dg.AssetExecutionContext, config: MappoCriticConfig, mlflow: MlflowTracking
) -> dg.Output:
    seeded = _with_seed(config, _seed(context), "ppo.seed")
    return _body(mappo_critic)(context, config=seeded, mlflow=mlflow)


@_seeded_asset(
    guided_plans,
    deps=[seed_diffusion_checkpoint, seed_mappo_critic],
    kinds={"pytorch", "parquet", "mlflow"},
    description="The guided_plans stage on the test scenarios with this seed's diffusion "
    "model and critic: every method's plans from the same noise.",
)
def seed_guided_plans(
    context: dg.AssetExecutionContext, config: GuidedPlansConfig, mlflow: MlflowTracking
) -> dg.Output:
    return _body(guided_plans)(context, config=config, mlflow=mlflow)


@_seeded_asset(
    metric_table,
    deps=[seed_guided_plans],
    kinds={"parquet", "mlflow"},
    description="The metric_table stage on this seed's plans: R_agent, R_obs, collision-free "
    "and the rest per scenario, method and repeat.",
)
def seed_metric_table(context: dg.AssetExecutionContext, mlflow: MlflowTracking) -> dg.Output:
    return _body(metric_table)(context, mlflow=mlflow)


SEED_ASSETS = [seed_diffusion_checkpoint, seed_mappo_critic, seed_guided_plans, seed_metric_table]


@dataclasses.dataclass(frozen=True)
class SeedEntry:
    """A seed's latest metric table in the store."""

    version: str
    path: Path


def materialised_seeds(instance: dg.DagsterInstance) -> dict[int, SeedEntry]:
    """seed -> its latest seed_study/metric_table, for the seeds materialised so far."""
    out = {}
    for partition in instance.get_dynamic_partitions(SEEDS.name):
        records = instance.fetch_materializations(
            dg.AssetRecordsFilter(asset_key=seed_metric_table.key, asset_partitions=[partition]),
            limit=1,
        ).records
        if records:
            mat = records[0].asset_materialization
            out[int(partition)] = SeedEntry(
                mat.tags["dagster/data_version"], Path(mat.metadata["path"].value)
            )
    return dict(sorted(out.items()))


def seed_profile(metric_table_dir: Path) -> dict[str, dict]:
    """The settings of every stage behind one seed's metric table, the seed left out, read
    from the store's records (each records its config and its upstreams' entries)."""
    profile, pending = {}, [("metric_table", metric_table_dir)]
    while pending:
        name, directory = pending.pop()
        record = read_record(directory, asset=name)
        config = dict(record.get("config", {}))
        if name.endswith("diffusion_checkpoint"):
            config.pop("seed", None)
        if name.endswith("mappo_critic"):
            config["ppo"] = {k: v for k, v in config.get("ppo", {}).items() if k != "seed"}
        profile[name] = config
        for upstream, entry in record.get("upstream_versions", {}).items():
            if upstream.startswith(f"{PREFIX}/") and entry.get("path"):
                pending.append((upstream, Path(entry["path"])))
    return profile


def check_one_profile(seeds: dict[int, SeedEntry]) -> None:
    """Every seed was trained and planned with the same settings, or StoreError naming the
    seeds and the stages that differ from the first seed's."""
    profiles = {seed: seed_profile(entry.path) for seed, entry in seeds.items()}
    first, reference = next(iter(profiles.items()))
    odd = {
        seed: sorted(k for k in {*p, *reference} if p.get(k) != reference.get(k))
        for seed, p in profiles.items()
        if p != reference
    }
    if odd:
        raise StoreError(
            f"seed_study partitions {sorted(odd)} were made with other settings than seed "
            f"{first} (stages {sorted({s for stages in odd.values() for s in stages})}); "
            "materialise them again with the study's profile: python -m pipeline.seed_runs "
            f"--seeds {','.join(map(str, sorted(odd)))} -c <the study's profile>"
        )


@dg.asset(
    key=[PREFIX, "summary"],
    code_version="2",  # 2: the collision-free plans pooled over seeds, with their interval
    group_name=GROUP,
    kinds={"parquet", "mlflow"},
    owners=["team:mrdiff"],
    deps=[seed_metric_table],
    description="Mean +- std over the materialised training seeds of each method's R_agent, "
    "R_obs, drop against the baseline and collision-free rate, with the per-seed table.",
)
def seed_study_summary(context: dg.AssetExecutionContext, mlflow: MlflowTracking) -> dg.Output:
    seeds = materialised_seeds(context.instance)
    if not seeds:
        raise StoreError(
            "no seed_study partition has been materialised; run python -m pipeline.seed_runs"
        )
    check_one_profile(seeds)  # before compute: a mixed study would average unlike runs

    def compute(log):
        rows = pd.concat(
            [
                seed_rows(
                    seed,
                    read_entry(e.path, asset="seed_study/metric_table", expected_version=e.version),
                )
                for seed, e in seeds.items()
            ],
            ignore_index=True,
        )
        summary = over_seeds(rows)
        flat = {
            f"{r.scenario}.{r.method}.{name}_{stat}": getattr(r, f"{name}_{stat}")
            for r in summary.itertuples()
            for name in ("r_agent", "r_obs", "r_agent_delta", "success_pct")
            for stat in ("mean", "std")
        } | {
            f"{r.scenario}.{r.method}.{name}": getattr(r, name)
            for r in summary.itertuples()
            for name in ("free_plans", "plans", "free_ci_low", "free_ci_high")
        }
        log(0, flat)
        figures = {
            f"seeds_{scenario}": plot_seed_study(
                rows[rows.scenario == scenario],
                summary[summary.scenario == scenario],
                title=f"scenario {scenario!r} over {len(seeds)} training seeds",
            )
            for scenario in summary.scenario.unique()
        }
        return StageResult(
            value=summary,
            metadata={**flat, "seeds": list(seeds)},
            figures=figures,
            tables={"seed_study": seed_study_markdown(summary, rows)},
        )

    # Every seed's version is an input, not only the latest event's.
    params = {"seed_versions": {str(seed): entry.version for seed, entry in seeds.items()}}
    return materialize(context, mlflow, config=params, compute=compute)
