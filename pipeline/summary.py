"""Print what the latest materialisation of each asset holds: `python -m pipeline.summary`.

Reads the Dagster instance at $DAGSTER_HOME (the Makefile sets it): numbers from each
asset's metadata, its MLflow run and where its value and figures are stored.
"""

import dagster as dg

from pipeline.definitions import defs

_SKIP = ("figure_", "path", "version", "mlflow_source")


def summary_lines(instance: dg.DagsterInstance) -> list[str]:
    lines = []
    graph = defs.resolve_asset_graph()
    for key in graph.toposorted_asset_keys:
        event = instance.get_latest_materialization_event(key)
        name = key.to_user_string()
        if event is None or event.asset_materialization is None:
            lines.append(f"{name}: not materialised yet")
            continue
        meta = event.asset_materialization.metadata
        lines.append(f"{name}:")
        for field, value in meta.items():
            if field.startswith(_SKIP) or field == "problems":
                continue
            shown = value.value if hasattr(value, "value") else value
            if isinstance(shown, float):
                shown = f"{shown:.4g}"
            lines.append(f"  {field}: {shown}")
        if "path" in meta:
            lines.append(f"  stored at: {meta['path'].value} (figures/ inside)")
        for check in graph.get_check_keys_for_assets([key]):
            record = instance.event_log_storage.get_latest_asset_check_execution_by_key(
                [check]
            ).get(check)
            evaluation = record.event.asset_check_evaluation if record and record.event else None
            status = (
                "not run" if evaluation is None else ("passed" if evaluation.passed else "FAILED")
            )
            lines.append(f"  check {check.name}: {status}")
    return lines


if __name__ == "__main__":
    print("\n".join(summary_lines(dg.DagsterInstance.get())))
