"""One materialisation of an mrdiff stage: cache lookup, MLflow run, store, Dagster output.

An asset body builds its mrdiff config and hands ``materialize`` a ``compute(log)``
closure that calls one library function. ``materialize`` derives the cache key
(docs/architecture.md, "Cache key"), replays a finished earlier result when the key
matches, and otherwise runs ``compute`` inside an MLflow run and stores the value under
the key.
"""

import base64
import dataclasses
import enum
import hashlib
import json
import re
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import dagster as dg

from pipeline.lineage import InputDataset, source_tags
from pipeline.progress import STAGES, Heartbeat, Measure, Progress
from pipeline.storage import (
    StoreError,
    Versioned,
    VersionedIOManager,
    latest_materialization,
    read_record,
    upstream_dependency,
    write_entry,
)
from pipeline.tracking import MlflowTracking

Log = Callable[[int, Mapping[str, float]], None]

# Figure and table names become file names in MLflow and in the store.
FIGURE_NAME = re.compile(r"[A-Za-z0-9_.-]+")

# Keys materialize() itself writes; a StageResult may not shadow them.
RESERVED_METADATA = (
    "path",
    "version",
    "cache_key",
    "cache_hit",
    "mlflow_run_id",
    "mlflow_url",
    "mlflow_source_run_id",
    "mlflow_source_url",
)


@dataclass
class StageResult:
    """What a stage's ``compute`` returns.

    ``metadata``: plain numbers, strings, bools, lists/dicts (JSON) or ``dg.MetadataValue``;
    ``figures``: name -> matplotlib Figure, logged to MLflow and embedded in Dagster;
    ``tables``: name -> markdown text, logged to MLflow and shown in Dagster.
    """

    value: Any
    metadata: dict[str, Any] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    tables: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class UpstreamVersion:
    """An upstream asset's latest materialisation, as the cache and MLflow see it."""

    data_version: str
    mlflow_run_id: str | None
    path: str | None = None
    """The stored value's directory (the materialisation's ``path``)."""


def _json_default(obj: Any) -> Any:
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, enum.Enum):
        return obj.value
    if hasattr(obj, "item"):  # numpy / torch scalars
        return obj.item()
    raise TypeError(f"config value of type {type(obj).__name__} is not JSON-serialisable")


def config_dict(config: Any) -> dict[str, Any]:
    """A dataclass, a Dagster/pydantic Config or a mapping as a plain JSON-able dict."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        config = dataclasses.asdict(config)
    elif hasattr(config, "model_dump"):
        config = config.model_dump()
    if not isinstance(config, Mapping):
        raise TypeError(f"config must be a dataclass, Config or dict, not {type(config).__name__}")
    # The round trip normalises tuples to lists, so equal configs give equal keys.
    return json.loads(json.dumps(dict(config), default=_json_default))


def cache_key(
    asset_key: str, code_version: str, config: Any, upstream_versions: Mapping[str, str]
) -> str:
    """sha256 over a canonical JSON (sorted keys) of the four things a value depends on."""
    payload = {
        "asset_key": asset_key,
        "code_version": code_version,
        "config": config_dict(config),
        "upstream_versions": dict(upstream_versions),
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()


def upstream_versions(context: dg.AssetExecutionContext) -> dict[str, UpstreamVersion]:
    """Data version and source MLflow run of each upstream's latest materialisation (in
    this partition, for an upstream partitioned like the asset)."""
    spec = context.assets_def.specs_by_key[context.asset_key]
    out: dict[str, UpstreamVersion] = {}
    for dep in sorted(spec.deps, key=lambda d: d.asset_key.to_user_string()):
        name = dep.asset_key.to_user_string()
        partitions = _partitions_apart(context, dep.asset_key)
        if partitions is not None:
            out[name] = _every_partition_version(context, dep.asset_key, partitions)
            continue
        _, partition = upstream_dependency(context, dep.asset_key)
        event = latest_materialization(context.instance, dep.asset_key, partition)
        if event is None or event.asset_materialization is None:
            shown = name + (f"[{partition}]" if partition is not None else "")
            raise StoreError(f"upstream asset {shown!r} has never been materialised")
        mat = event.asset_materialization
        # An upstream without a data version still changes the key at each materialisation.
        # (An EventLogEntry has no storage_id; its run and time identify the event.)
        version = (mat.tags or {}).get("dagster/data_version") or (
            f"event-{event.run_id or 'runless'}-{event.timestamp}"
        )
        run = mat.metadata.get("mlflow_source_run_id")
        path = mat.metadata.get("path")
        out[name] = UpstreamVersion(
            version, run.value if run is not None else None, path.value if path else None
        )
    return out


def _partitions_apart(
    context: dg.AssetExecutionContext, key: dg.AssetKey
) -> dg.PartitionsDefinition | None:
    """The upstream's partitions when they are not the asset's own (a summary over them)."""
    layer = context.job_def.asset_layer
    theirs = layer.get(key).partitions_def if layer.has(key) else None
    return theirs if theirs is not None and theirs != context.assets_def.partitions_def else None


def _every_partition_version(
    context: dg.AssetExecutionContext, key: dg.AssetKey, partitions: dg.PartitionsDefinition
) -> UpstreamVersion:
    """One version over every materialised partition of an upstream: which partition
    happened to finish last must not change a summary's cache key."""
    versions = {}
    for partition in partitions.get_partition_keys(dynamic_partitions_store=context.instance):
        event = latest_materialization(context.instance, key, partition)
        if event is not None and event.asset_materialization is not None:
            versions[partition] = (event.asset_materialization.tags or {}).get(
                "dagster/data_version", f"event-{event.run_id}-{event.timestamp}"
            )
    if not versions:
        raise StoreError(f"upstream asset {key.to_user_string()!r} has no materialised partition")
    digest = hashlib.sha256(json.dumps(versions, sort_keys=True).encode()).hexdigest()
    return UpstreamVersion(f"partitions-{digest}", None)


def input_datasets(upstream: Mapping[str, UpstreamVersion]) -> list[InputDataset]:
    """Each upstream as an MLflow input: its data version and its stored value file."""
    inputs = []
    for name, up in upstream.items():
        source = None
        if up.path:
            directory = Path(up.path)
            try:  # the value file itself when its record says which it is
                source = directory / read_record(directory, asset=name)["value_file"]
            except (StoreError, KeyError):
                source = directory
        inputs.append(InputDataset(name, up.data_version, source, up.mlflow_run_id))
    return inputs


def _metadata_value(key: str, value: Any) -> dg.MetadataValue:
    if isinstance(value, dg.MetadataValue):
        return value
    if isinstance(value, bool):
        return dg.MetadataValue.bool(value)
    if isinstance(value, int):
        return dg.MetadataValue.int(value)
    if isinstance(value, float):
        return dg.MetadataValue.float(value)
    if isinstance(value, str):
        return dg.MetadataValue.text(value)
    if isinstance(value, Path):
        return dg.MetadataValue.path(str(value))
    if isinstance(value, list | tuple | Mapping):
        return dg.MetadataValue.json(json.loads(json.dumps(value, default=_json_default)))
    if hasattr(value, "item"):
        return _metadata_value(key, value.item())
    raise TypeError(f"metadata {key!r}: cannot record a {type(value).__name__}")


def _shown_metadata(
    pngs: Mapping[str, bytes], tables: Mapping[str, str]
) -> dict[str, dg.MetadataValue]:
    """Figures as markdown with the PNG embedded (a data URI), tables as markdown."""
    shown = {}
    for name, png in pngs.items():
        data = base64.b64encode(png).decode("ascii")
        shown[f"figure_{name}"] = dg.MetadataValue.md(f"![{name}](data:image/png;base64,{data})")
    for name, text in tables.items():
        shown[f"table_{name}"] = dg.MetadataValue.md(text)
    return shown


def _store_for(context: dg.AssetExecutionContext) -> VersionedIOManager:
    key = context.assets_def.get_io_manager_key_for_asset_key(context.asset_key)
    store = getattr(context.resources, key)
    if not isinstance(store, VersionedIOManager):
        raise TypeError(
            f"asset {context.asset_key.to_user_string()!r} uses IO manager {key!r} of type "
            f"{type(store).__name__}; materialize() needs a VersionedIOManager"
        )
    return store


def _output(version: str, metadata: dict[str, dg.MetadataValue], value: Any) -> dg.Output:
    # data_version on Output is marked beta in Dagster 1.13; it is the documented way.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", dg.BetaWarning)
        return dg.Output(
            Versioned(value, version), data_version=dg.DataVersion(version), metadata=metadata
        )


def materialize(
    context: dg.AssetExecutionContext,
    tracking: MlflowTracking,
    *,
    config: Any,
    compute: Callable[[Log], StageResult],
    progress: Measure | None = None,
) -> dg.Output:
    """Materialise the current asset: replay a cached result or run ``compute(log)``.

    ``config``: the stage's mrdiff config (dataclass or dict); it is the MLflow params and
    part of the cache key. ``compute`` is called only on a cache miss, with the MLflow
    ``log(step, metrics)`` callback; upstream values it needs come from the asset's
    arguments or, loaded lazily, from ``storage.load_upstream``. ``progress``: how the
    stage measures how far it is (default: its entry in ``progress.STAGES``); the
    callback reports share done, elapsed time, ETA and key figures every few seconds.
    """
    asset = context.asset_key.to_user_string()
    code_version = context.assets_def.code_versions_by_key.get(context.asset_key)
    if not code_version:
        raise ValueError(f"asset {asset!r} needs a code_version: the cache key depends on it")
    params = config_dict(config)
    upstream = upstream_versions(context)
    key = cache_key(asset, code_version, params, {a: u.data_version for a, u in upstream.items()})
    store = _store_for(context)
    tags = {
        "dagster.run_id": context.run.run_id,
        "dagster.asset_key": asset,
        "dagster.code_version": code_version,
        "mrdiff.cache_key": key,
        **{f"mrdiff.upstream.{a}": u.mlflow_run_id for a, u in upstream.items() if u.mlflow_run_id},
        **source_tags(getattr(context.assets_def.op.compute_fn, "decorated_fn", None)),
    }
    inputs = input_datasets(upstream)
    cached = store.finished_entry(context.asset_key, key)
    if cached is not None:
        return _replay(context, tracking, key, *cached, tags=tags, params=params, inputs=inputs)

    start = time.monotonic()
    with tracking.open_run(
        asset_key=asset, tags={**tags, "mrdiff.cache_hit": "false"}, params=params, inputs=inputs
    ) as run:
        context.log.info(f"cache miss {key[:12]}; MLflow run {run.url}")
        reporter = Progress(
            asset,
            # A prefixed copy of a stage (seed_study/diffusion_checkpoint) measures like it.
            progress or STAGES.get(asset) or STAGES.get(context.asset_key.path[-1]),
            params,
            say=context.log.info,
            record=run.log,
        )
        with Heartbeat(reporter, reporter.every_s):
            result = compute(reporter)
        if reporter.elapsed() >= reporter.every_s:  # a closing line for a long stage
            reporter.finish()
        if not isinstance(result, StageResult):
            raise TypeError(
                f"compute of {asset!r} returned {type(result).__name__}, not StageResult"
            )
        bad = [n for n in [*result.figures, *result.tables] if not FIGURE_NAME.fullmatch(n)]
        if bad:
            raise ValueError(f"figure and table names must match {FIGURE_NAME.pattern}: {bad}")
        pngs = {name: run.log_figure(fig, name) for name, fig in result.figures.items()}
        for name, text in result.tables.items():
            run.log_table_markdown(text, name)
        shown = _shown_metadata(pngs, result.tables)
        clash = sorted(set(result.metadata) & {*RESERVED_METADATA, *shown})
        if clash:
            raise ValueError(f"StageResult metadata keys {clash} are taken by materialize()")
        user_meta = {k: _metadata_value(k, v) for k, v in result.metadata.items()}
        entry = {
            "asset_key": asset,
            "version": key,
            "code_version": code_version,
            "config": params,
            "upstream_versions": {a: dataclasses.asdict(u) for a, u in upstream.items()},
            "dagster_run_id": context.run.run_id,
            "mlflow_run_id": run.run_id,
            "mlflow_url": run.url,
            "figures": {n: f"figures/{n}.png" for n in pngs},
            "tables": dict(result.tables),
            # Dagster's own serialiser round-trips every MetadataValue kind exactly.
            "metadata": json.loads(dg.serialize_value(user_meta)),
            "compute_seconds": time.monotonic() - start,
        }
        # The MLflow artifact is logged from the temp dir, before the rename commits the
        # entry: a failure in either leaves no cache entry and a FAILED run.
        with store.staging(context.asset_key, key) as tmp:
            files = {f"figures/{n}.png": png for n, png in pngs.items()}
            value_file = write_entry(tmp, result.value, record=entry, files=files)
            run.log_asset_file(value_file)
        # A concurrent materialisation of the same key may have committed first; then its
        # entry stays and ours is dropped, so the value's source is the run that wrote it.
        stored = read_record(store.version_dir(context.asset_key, key), asset=asset)
        source_id = stored.get("mlflow_run_id") or run.run_id
        source_url = stored.get("mlflow_url") or run.url
        if source_id != run.run_id:
            run.set_tags({"mrdiff.source_run_id": source_id})
            context.log.warning(
                f"another materialisation stored {key[:12]} first; its value (MLflow run "
                f"{source_url}) is the stored one, this run's copy was dropped"
            )
    metadata = {
        **user_meta,
        **shown,
        **_tracking_metadata(run.run_id, run.url, source_id, source_url, key, hit=False),
    }
    return _output(key, metadata, result.value)


def _replay(
    context: dg.AssetExecutionContext,
    tracking: MlflowTracking,
    key: str,
    path: Path,
    record: dict[str, Any],
    *,
    tags: dict[str, str],
    params: dict[str, Any],
    inputs: list[InputDataset],
) -> dg.Output:
    """A cache hit: an MLflow run that points at the source run, and the recorded metadata."""
    asset = context.asset_key.to_user_string()
    source_id = record.get("mlflow_run_id", "")
    source_url = record.get("mlflow_url", "")
    hit_tags = {**tags, "mrdiff.cache_hit": "true", "mrdiff.source_run_id": source_id}
    with tracking.open_run(asset_key=asset, tags=hit_tags, params=params, inputs=inputs) as run:
        context.log.info(f"cache hit {key[:12]}: value of MLflow run {source_url or source_id}")
    metadata: dict[str, dg.MetadataValue] = {}
    if record.get("metadata"):
        metadata.update(dg.deserialize_value(json.dumps(record["metadata"]), dict))
    pngs = {
        name: (path / rel).read_bytes()
        for name, rel in record.get("figures", {}).items()
        if (path / rel).is_file()
    }
    metadata.update(_shown_metadata(pngs, record.get("tables", {})))
    metadata.update(_tracking_metadata(run.run_id, run.url, source_id, source_url, key, hit=True))
    return _output(key, metadata, None)


def _tracking_metadata(
    run_id: str, url: str, source_id: str, source_url: str, key: str, *, hit: bool
) -> dict[str, dg.MetadataValue]:
    meta = {
        "mlflow_run_id": dg.MetadataValue.text(run_id),
        "mlflow_url": dg.MetadataValue.url(url),
        "mlflow_source_run_id": dg.MetadataValue.text(source_id),
        "cache_key": dg.MetadataValue.text(key),
        "cache_hit": dg.MetadataValue.bool(hit),
    }
    if source_url:
        meta["mlflow_source_url"] = dg.MetadataValue.url(source_url)
    return meta
