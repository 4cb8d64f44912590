"""Which assets are unsynced, and the selection that brings them back in sync.

`python -m pipeline.stale` prints each unsynced asset with Dagster's reasons (the same
status the UI shows as "Unsynced": a changed code_version, or an upstream materialised
since); `--selection` prints the stale assets and everything downstream of them as one
comma-separated `--select` value, which `make rerun-stale` hands to
`dagster asset materialize`. Assets never materialised are listed, not selected.
"""

import argparse
from collections.abc import Iterable

import dagster as dg
from dagster._core.definitions.data_version import CachingStaleStatusResolver, StaleStatus
from dagster._core.loader import LoadingContext


class _Loading(LoadingContext):
    """The per-request cache the resolver expects (the webserver passes its request)."""

    def __init__(self, instance: dg.DagsterInstance):
        self._instance = instance
        self._loaders = {}

    @property
    def instance(self) -> dg.DagsterInstance:
        return self._instance

    @property
    def loaders(self) -> dict:
        return self._loaders


def sync_status(
    instance: dg.DagsterInstance, defs: dg.Definitions
) -> dict[str, tuple[str, list[str]]]:
    """asset -> (FRESH | STALE | MISSING, reasons), in topological order."""
    graph = defs.resolve_asset_graph()
    resolver = CachingStaleStatusResolver(instance, graph, _Loading(instance))
    out = {}
    for key in graph.toposorted_asset_keys:
        if not graph.get(key).is_materializable:
            continue
        status = resolver.get_status(key)
        causes = resolver.get_stale_causes(key)
        reasons = [f"{c.key.asset_key.to_user_string()}: {c.reason}" for c in causes]
        out[key.to_user_string()] = (status.value, reasons if status == StaleStatus.STALE else [])
    return out


def rerun_selection(defs: dg.Definitions, stale: Iterable[str]) -> list[str]:
    """The stale assets and all their downstream assets, in topological order."""
    graph = defs.resolve_asset_graph()
    keys = {dg.AssetKey.from_user_string(name) for name in stale}
    chosen, frontier = set(keys), list(keys)
    while frontier:
        for child in graph.get(frontier.pop()).child_keys:
            if child not in chosen:
                chosen.add(child)
                frontier.append(child)
    return [k.to_user_string() for k in graph.toposorted_asset_keys if k in chosen]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--selection", action="store_true", help="print only the comma-separated selection"
    )
    args = parser.parse_args(argv)
    from pipeline.definitions import defs

    with dg.DagsterInstance.get() as instance:
        status = sync_status(instance, defs)
    stale = [name for name, (state, _) in status.items() if state == StaleStatus.STALE.value]
    selection = rerun_selection(defs, stale)
    if args.selection:
        print(",".join(selection))
        return
    for name, (state, reasons) in status.items():
        print(f"{name}: {state.lower()}" + "".join(f"\n  {r}" for r in reasons))
    print(f"rerun: {', '.join(selection) or 'nothing'}")


if __name__ == "__main__":
    main()
