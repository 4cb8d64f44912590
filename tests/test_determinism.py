"""Same seed, same bytes: every asset (the tiny profile) materialised twice, each time in a
fresh home (its own Dagster instance, asset store and MLflow store), gets the same data
version (its cache key) and the same stored value, and the metric tables the same numbers.
A difference fails on the first asset in lineage order, naming what differs.

Measured durations are the one thing a rerun changes; they are named below and left out.
Both runs share this process and so its torch thread count: torch's float reductions depend
on the thread count, so another count gives other digits (docs/decisions.md).
"""

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import dagster as dg
import pandas as pd
import pytest
import torch
from conftest import fresh_home
from contracts import ASSETS
from tiny_profile import TINY_PIPELINE_OPS

from pipeline import home as mrdiff_home
from pipeline.definitions import defs
from pipeline.storage import VersionedIOManager, read_entry, read_record
from pipeline.tracking import MlflowTracking

pytestmark = pytest.mark.slow

# Every asset, each after its inputs.
LINEAGE = tuple(ASSETS)
# Wall-clock durations stored in a value (a column of a table, a key of a dict).
WALL_CLOCK_FIELDS = {
    "single_agent_policy": {"wall_seconds"},
    "mappo_critic": {"wall_seconds"},
    "guided_plans": {"plan_seconds"},
    "metric_table": {"plan_seconds"},
}
# Materialisation metadata naming this run, its MLflow run or a path in its home.
RUN_METADATA = {
    "path",
    "gif",
    "mlflow_run_id",
    "mlflow_url",
    "mlflow_source_run_id",
    "mlflow_source_url",
}
WALL_CLOCK_METADATA = re.compile(r"(train|execution|plan)_seconds(_\w+)?")
# The tiny profile, planning the paper's 4 robots only: 8 and 16 robots run the same code
# (the set critic, the re-timing) and would triple the test's time.
OPS = {
    **TINY_PIPELINE_OPS,
    "guided_plans": {
        "config": {**TINY_PIPELINE_OPS["guided_plans"]["config"], "scenarios": ["paper"]}
    },
}


@dataclasses.dataclass(frozen=True)
class Materialised:
    data_version: str
    sha256: str
    """Of the stored value file, as its ``record.json`` gives it."""
    value: Any
    metadata: dict[str, Any]


def materialise(ops: dict, assets: tuple[str, ...] = LINEAGE) -> dict[str, Materialised]:
    """``assets`` (with their checks) in the current home; each one's materialisation."""
    home = mrdiff_home.mrdiff_home()
    out = {}
    with dg.DagsterInstance.local_temp(
        str(mrdiff_home.dagster_home()), overrides={"telemetry": {"enabled": False}}
    ) as instance:
        result = dg.materialize(
            [*defs.assets, *defs.asset_checks],
            instance=instance,
            selection=[dg.AssetKey(name) for name in assets],
            resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
            # Dagster takes config only for the selected ops (an asset's checks start with it).
            run_config={"ops": {k: v for k, v in ops.items() if k.startswith(assets)}},
            raise_on_error=False,
        )
        assert result.success, f"materialising {assets} failed in {home}"
        for name in assets:
            event = instance.get_latest_materialization_event(dg.AssetKey(name))
            mat = event.asset_materialization
            version = mat.tags["dagster/data_version"]  # as Dagster's event log has it
            directory = Path(mat.metadata["path"].value)
            assert directory.is_relative_to(home), directory  # the homes share nothing
            out[name] = Materialised(
                data_version=version,
                sha256=read_record(directory, asset=name)["sha256"],
                value=read_entry(directory, asset=name, expected_version=version),
                metadata={k: v.value for k, v in mat.metadata.items()},
            )
    return out


def _leaves(value: Any, path: str = "", out: dict | None = None) -> dict[str, Any]:
    """Nested dicts and lists as ``{".a.b[2]": leaf}``."""
    out = {} if out is None else out
    if isinstance(value, dict):
        for key, item in value.items():
            _leaves(item, f"{path}.{key}", out)
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _leaves(item, f"{path}[{i}]", out)
    else:
        out[path] = value
    return out


def _same(a: Any, b: Any) -> bool:
    """Bit for bit; a NaN equals a NaN."""
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        same_kind = (a.dtype, a.shape) == (b.dtype, b.shape)
        return same_kind and a.numpy().tobytes() == b.numpy().tobytes()
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def _shown(leaves: dict[str, Any], path: str) -> str:
    if path not in leaves:
        return "missing"
    leaf = leaves[path]
    if isinstance(leaf, torch.Tensor):
        return f"a {tuple(leaf.shape)} tensor"
    text = repr(leaf)
    return text if len(text) <= 80 else f"{text[:77]}..."


def differences(a: Any, b: Any) -> dict[str, str]:
    """Top-level field (a table's column, a dict's key) -> what differs in it."""
    if isinstance(a, pd.DataFrame):
        if list(a.columns) != list(b.columns) or len(a) != len(b):
            return {"shape": f"{list(a.columns)} x {len(a)} != {list(b.columns)} x {len(b)}"}
        out = {}
        for column in a.columns:
            x, y = a[column], b[column]
            if not x.equals(y):
                (rows,) = (~((x == y) | (x.isna() & y.isna()))).to_numpy().nonzero()
                row = int(rows[0]) if len(rows) else 0
                out[column] = (
                    f"{len(rows)} of {len(a)} rows, first row {row}: "
                    f"{x.iloc[row]!r} != {y.iloc[row]!r}"
                )
        return out
    left, right = _leaves(a), _leaves(b)
    out = {}
    for path in sorted(set(left) | set(right)):
        if path not in left or path not in right or not _same(left[path], right[path]):
            field = re.split(r"[.\[]", path[1:])[0]
            out.setdefault(field, f"{path}: {_shown(left, path)} != {_shown(right, path)}")
    return out


def _without_last_column(table: str) -> str:
    return "\n".join(line.rstrip(" |").rsplit("|", 1)[0] for line in table.splitlines())


def comparable_metadata(name: str, metadata: dict[str, Any]) -> dict[str, Any]:
    """The metadata a rerun must reproduce: all but the run's identity and the durations."""
    out = {
        k: v
        for k, v in metadata.items()
        if k not in RUN_METADATA and not WALL_CLOCK_METADATA.fullmatch(k)
    }
    if name == "metric_table":  # the summary's last column is the plan time
        assert out["table_summary"].splitlines()[0].rstrip(" |").endswith("plan s (most)")
        out["table_summary"] = _without_last_column(out["table_summary"])
    return out


def first_difference(a: dict[str, Materialised], b: dict[str, Materialised]) -> str | None:
    """'<asset>: <what differs>' for the first asset in lineage order that differs."""
    for name in LINEAGE:
        x, y = a[name], b[name]
        if x.data_version != y.data_version:
            return f"{name}: data version (cache key) {x.data_version} != {y.data_version}"
        durations = WALL_CLOCK_FIELDS.get(name, set())
        differs = {k: v for k, v in differences(x.value, y.value).items() if k not in durations}
        if differs:
            fields = "; ".join(f"{k} ({v})" for k, v in differs.items())
            return f"{name}: stored value differs in {fields}"
        if not durations and x.sha256 != y.sha256:
            return f"{name}: content digest {x.sha256} != {y.sha256}, the values being equal"
        meta = differences(
            comparable_metadata(name, x.metadata), comparable_metadata(name, y.metadata)
        )
        if meta:
            return f"{name}: materialisation metadata differs in {'; '.join(meta.values())}"
    return None


def test_two_fresh_homes_give_the_same_bytes(tmp_path, monkeypatch, _mlflow_template_db):
    graph = defs.resolve_asset_graph()
    assert set(LINEAGE) == {key.to_user_string() for key in graph.get_all_asset_keys()}
    for i, name in enumerate(LINEAGE):  # each asset after its inputs
        parents = {p.to_user_string() for p in graph.get(dg.AssetKey(name)).parent_keys}
        assert parents <= set(LINEAGE[:i]), (name, parents)

    fresh_home(tmp_path / "home-a", monkeypatch, _mlflow_template_db)
    first = materialise(OPS)
    fresh_home(tmp_path / "home-b", monkeypatch, _mlflow_template_db)
    second = materialise(OPS)
    difference = first_difference(first, second)
    assert difference is None, f"two fresh homes differ; the first asset that does: {difference}"
    for name in ("metric_table", "execution_table"):  # the metric tables, number for number
        durations = list(WALL_CLOCK_FIELDS.get(name, ()))
        pd.testing.assert_frame_equal(
            first[name].value.drop(columns=durations), second[name].value.drop(columns=durations)
        )

    # MuJoCo's thread count (all cores by default) changes no byte of the cars' runs.
    execution = {"config": {**OPS["executed_plans"]["config"], "sim": {"nthread": 1}}}
    one_thread = materialise({**OPS, "executed_plans": execution}, LINEAGE[-2:])
    for name in LINEAGE[-2:]:
        assert one_thread[name].data_version != second[name].data_version  # another config
        assert one_thread[name].sha256 == second[name].sha256, (
            name,
            differences(second[name].value, one_thread[name].value),
        )

    # The guard itself: a changed number is named, and an earlier asset's change comes first.
    plans = second["guided_plans"].value.copy()
    plans.loc[7, "x"] += 1e-3
    changed = {**second, "guided_plans": dataclasses.replace(second["guided_plans"], value=plans)}
    assert first_difference(first, changed).startswith(
        "guided_plans: stored value differs in x (1 of "
    )
    changed["trajectories"] = dataclasses.replace(second["trajectories"], data_version="0" * 64)
    assert first_difference(first, changed).startswith("trajectories: data version")
