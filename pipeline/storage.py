"""Immutable, versioned storage of asset values (docs/architecture.md, "Asset store").

One directory per (asset, version): ``<home>/store/<asset_key>/<version>/`` holding the
value file, ``record.json`` (format, checksum, and whatever the stage recorded: MLflow run,
metadata, figures) and optional extra files. A version directory appears only complete: it
is written as a temp directory beside it and renamed into place, so a materialisation
killed midway leaves a ``.tmp-*`` directory that nothing reads.
"""

import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dagster as dg
import pandas as pd
import torch

from pipeline import home

RECORD = "record.json"
VALUE_FILES = {"parquet": "value.parquet", "torch": "value.pt", "json": "value.json"}


class StoreError(RuntimeError):
    """A stored value is missing, corrupted, or cannot be stored."""


@dataclass(frozen=True)
class Versioned:
    """An asset's value with its version (the cache key); what assets return.

    ``value=None`` means "already in the store under this version" (a cache hit).
    """

    value: Any
    version: str


def _asset_name(asset_key: dg.AssetKey | str) -> str:
    return asset_key.to_user_string() if isinstance(asset_key, dg.AssetKey) else asset_key


def _has_tensor(value: Any) -> bool:
    if isinstance(value, torch.Tensor):
        return True
    if isinstance(value, Mapping):
        return any(_has_tensor(v) for v in value.values())
    if isinstance(value, list | tuple):
        return any(_has_tensor(v) for v in value)
    return False


def _check_weights_only(value: Any, where: str = "value") -> None:
    """Reject what ``torch.load(weights_only=True)`` would refuse, before writing."""
    if isinstance(value, torch.Tensor | int | float | bool | str | type(None)):
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_weights_only(v, f"{where}[{k!r}]")
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_weights_only(v, f"{where}[{i}]")
        return
    raise StoreError(
        f"{where} is a {type(value).__name__}; a tensor dict may hold only tensors, "
        "numbers, strings, None, lists and dicts (convert numpy arrays with torch.as_tensor)"
    )


def value_format(value: Any) -> str:
    """``parquet`` for a DataFrame, ``torch`` for a dict holding tensors, else ``json``."""
    if isinstance(value, pd.DataFrame):
        return "parquet"
    if isinstance(value, Mapping) and _has_tensor(value):
        _check_weights_only(value)
        return "torch"
    if isinstance(value, Mapping):
        return "json"
    raise StoreError(
        f"cannot store a {type(value).__name__}: supported values are a pandas DataFrame, "
        "a dict of tensors and plain data, and a JSON-able dict"
    )


def write_value(value: Any, directory: Path) -> Path:
    """Write ``value`` into ``directory`` in its format; returns the file."""
    fmt = value_format(value)
    path = directory / VALUE_FILES[fmt]
    if fmt == "parquet":
        value.to_parquet(path, engine="pyarrow")
    elif fmt == "torch":
        torch.save(dict(value), path)
    else:
        try:
            text = json.dumps(value, indent=1, sort_keys=True)
        except TypeError as exc:
            raise StoreError(f"cannot store dict as JSON: {exc}") from exc
        path.write_text(text)
    return path


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def write_entry(
    directory: Path,
    value: Any,
    *,
    record: Mapping[str, Any] | None = None,
    files: Mapping[str, bytes] | None = None,
) -> Path:
    """Value, extra files (relative path -> bytes) and ``record.json``; returns the value file.

    The record goes last and carries the value's checksum, so a readable record vouches for
    the whole entry.
    """
    value_file = write_value(value, directory)
    for rel, data in (files or {}).items():
        target = directory / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    full = {
        **(record or {}),
        "value_file": value_file.name,
        "sha256": _sha256(value_file),
        "written_at": time.time(),
    }
    (directory / RECORD).write_text(json.dumps(full, indent=1, sort_keys=True))
    return value_file


def read_record(version_dir: Path, *, asset: str) -> dict[str, Any]:
    """The entry's ``record.json``; StoreError naming the asset and file if unreadable."""
    path = version_dir / RECORD
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise StoreError(f"asset {asset!r}: cannot read {path}: {exc}") from exc


def _verified_value_file(version_dir: Path, record: Mapping[str, Any], *, asset: str) -> Path:
    path = version_dir / str(record.get("value_file", ""))
    if not path.is_file():
        raise StoreError(f"asset {asset!r}: stored value file {path} is missing")
    if _sha256(path) != record.get("sha256"):
        raise StoreError(f"asset {asset!r}: stored value file {path} is corrupted (checksum)")
    return path


def read_entry(version_dir: Path, *, asset: str, expected_version: str | None = None) -> Any:
    """Load the stored value after checking its checksum against the record."""
    record = read_record(version_dir, asset=asset)
    if expected_version is not None and record.get("version") not in (None, expected_version):
        raise StoreError(
            f"asset {asset!r}: {version_dir} holds version {record.get('version')}, "
            f"the materialisation says {expected_version}"
        )
    path = _verified_value_file(version_dir, record, asset=asset)
    try:
        if path.suffix == ".parquet":
            return pd.read_parquet(path, engine="pyarrow")
        if path.suffix == ".pt":
            return torch.load(path, weights_only=True)
        return json.loads(path.read_text())
    except Exception as exc:
        raise StoreError(f"asset {asset!r}: cannot load stored value file {path}: {exc}") from exc


def latest_materialization(
    instance: dg.DagsterInstance, asset_key: dg.AssetKey, partition: str | None = None
) -> dg.EventLogEntry | None:
    """The asset's latest materialisation event, of ``partition`` when one is given."""
    if partition is None:
        return instance.get_latest_materialization_event(asset_key)
    records = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=asset_key, asset_partitions=[partition]), limit=1
    ).records
    return records[0].event_log_entry if records else None


def load_latest(
    instance: dg.DagsterInstance, asset_key: dg.AssetKey | str, partition: str | None = None
) -> Any:
    """The value the asset's latest materialisation (of ``partition``, when given) points to
    (its ``path`` metadata)."""
    key = dg.AssetKey.from_user_string(asset_key) if isinstance(asset_key, str) else asset_key
    name = key.to_user_string() + (f"[{partition}]" if partition is not None else "")
    event = latest_materialization(instance, key, partition)
    if event is None or event.asset_materialization is None:
        raise StoreError(f"asset {name!r} has never been materialised in this Dagster instance")
    mat = event.asset_materialization
    if "path" not in mat.metadata:
        raise StoreError(f"asset {name!r}: its latest materialisation has no 'path' metadata")
    version = mat.tags.get("dagster/data_version") if mat.tags else None
    try:
        return read_entry(Path(mat.metadata["path"].value), asset=name, expected_version=version)
    except StoreError as exc:  # a downstream fails here: say how to repair the upstream
        raise StoreError(
            f"{exc}; materialise {name!r} again: its broken entry is moved aside and recomputed"
        ) from exc.__cause__  # one message, still chained to the torch/pyarrow error if any


def upstream_dependency(
    context: dg.AssetExecutionContext, asset_key: dg.AssetKey | str
) -> tuple[dg.AssetKey, str | None]:
    """The dependency of the current asset that ``asset_key`` names, and its partition to read.

    A name matches a dependency's whole key or, failing that, its last part: a stage body
    shared by a prefixed copy of the stage (``seed_study/guided_plans``) loads its input
    ``diffusion_checkpoint`` from its own prefixed dependency. A dependency partitioned like
    the current asset is read in the current partition; any other one at its latest.
    """
    key = dg.AssetKey.from_user_string(asset_key) if isinstance(asset_key, str) else asset_key
    spec = context.assets_def.specs_by_key[context.asset_key]
    deps = [dep.asset_key for dep in spec.deps]
    if key not in deps:
        same_name = [dep for dep in deps if dep.path[-1] == key.path[-1]]
        if len(same_name) == 1:
            key = same_name[0]
    if not context.has_partition_key or key not in deps:
        return key, None
    dep_partitions = context.job_def.asset_layer.get(key).partitions_def
    own = context.assets_def.partitions_def
    return key, (context.partition_key if dep_partitions == own else None)


def load_upstream(context: dg.AssetExecutionContext, asset_key: dg.AssetKey | str) -> Any:
    """Load an upstream declared with ``deps=[...]`` only when needed (inside ``compute``),
    so a cache hit never reads a large input."""
    return load_latest(context.instance, *upstream_dependency(context, asset_key))


class VersionedIOManager(dg.ConfigurableIOManager):
    """Stores ``Versioned`` outputs immutably, one directory per version."""

    base_dir: str | None = None
    """Store root; None means ``<home>/store``."""

    def root(self) -> Path:
        return Path(self.base_dir).resolve() if self.base_dir else home.store_root()

    def _get_path(self, asset_key: dg.AssetKey | str, version: str) -> Path:
        key = dg.AssetKey.from_user_string(asset_key) if isinstance(asset_key, str) else asset_key
        return self.root().joinpath(*key.path, version)

    def version_dir(self, asset_key: dg.AssetKey | str, version: str) -> Path:
        """Where the entry of (asset, version) is, committed or not."""
        return self._get_path(asset_key, version)

    def has_version(self, asset_key: dg.AssetKey | str, version: str) -> bool:
        """A committed entry exists (temp dirs of killed writers do not count)."""
        return (self._get_path(asset_key, version) / RECORD).is_file()

    @contextmanager
    def staging(self, asset_key: dg.AssetKey | str, version: str) -> Iterator[Path]:
        """A temp dir beside the version dir, renamed into place when the block succeeds.

        An error in the block removes the temp dir. If another writer committed the same
        version meanwhile, its entry stays (same key, same value) and ours is dropped.
        """
        final = self._get_path(asset_key, version)
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{version[:16]}-", dir=final.parent))
        try:
            yield tmp
            try:
                os.rename(tmp, final)
            except OSError:
                if not self.has_version(asset_key, version):
                    raise
                shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def finished_entry(
        self, asset_key: dg.AssetKey | str, version: str
    ) -> tuple[Path, dict[str, Any]] | None:
        """Directory and record of a committed, intact entry, else None.

        A broken entry (unreadable record, missing or altered value file) is moved aside to
        ``.corrupt-*`` so the caller can recompute the same version.
        """
        path = self._get_path(asset_key, version)
        if not path.exists():
            return None
        name = _asset_name(asset_key)
        try:
            record = read_record(path, asset=name)
            _verified_value_file(path, record, asset=name)
        except StoreError as exc:
            # Unique per process and instant: a name taken already would fail the rename.
            moved = path.with_name(f".corrupt-{version[:16]}-{time.time_ns()}-{os.getpid()}")
            try:
                os.rename(path, moved)
            except FileNotFoundError:  # a concurrent materialisation moved it aside first
                return None
            dg.get_dagster_logger().warning(f"{exc}; entry moved to {moved}, recomputing")
            return None
        return path, record

    def handle_output(self, context: dg.OutputContext, obj: Versioned) -> None:
        name = context.asset_key.to_user_string()
        if not isinstance(obj, Versioned):
            raise StoreError(
                f"asset {name!r} returned a {type(obj).__name__}; VersionedIOManager stores "
                "Versioned(value, version) (pipeline.stage.materialize returns one)"
            )
        path = self._get_path(context.asset_key, obj.version)
        if not path.exists():
            if obj.value is None:
                raise StoreError(f"asset {name!r}: version {obj.version} is not in the store")
            with self.staging(context.asset_key, obj.version) as tmp:
                write_entry(tmp, obj.value, record={"asset_key": name, "version": obj.version})
        context.add_output_metadata(
            {"path": dg.MetadataValue.path(str(path)), "version": obj.version}
        )

    def load_input(self, context: dg.InputContext) -> Any:
        return load_latest(context.instance, context.asset_key)
