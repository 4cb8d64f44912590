"""Every op's config as a run with a profile gets it: the defaults, with the profile's values.

A profile YAML carries only what differs from the defaults (the library dataclasses'); this
prints the whole run config, nested as the stages take it, so a value can be looked up or
copied into a profile. A value the op does not accept fails as the run would, naming it.

    .venv/bin/python -m pipeline.profile configs/smoke.yaml [--op guided_plans]
"""

import argparse
import inspect
from pathlib import Path
from typing import Any

import yaml

from pipeline.edge import ConfigFieldError


def stage_configs() -> dict[str, type]:
    """op name -> its Dagster Config class, for every asset and check of the main location
    that takes one, in lineage order."""
    from pipeline.definitions import defs

    configs = {}
    for assets_def in defs.get_repository_def().asset_graph.assets_defs:
        node = assets_def.node_def
        parameter = inspect.signature(node.compute_fn.decorated_fn).parameters.get("config")
        if parameter is not None:
            configs[node.name] = parameter.annotation
    return configs


def resolved(profile: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``{op: {"config": every field}}``: each op's config class built from the profile's
    values for it (the defaults elsewhere)."""
    ops = (profile or {}).get("ops") or {}
    configs = stage_configs()
    unknown = sorted(set(ops) - set(configs))
    if unknown:
        raise ConfigFieldError(f"the profile names ops {unknown}; accepted: {sorted(configs)}")
    out = {}
    for op, cls in configs.items():
        values = (ops.get(op) or {}).get("config") or {}
        out[op] = {"config": cls(**values).model_dump()}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("profile", type=Path, help="a run-config YAML (configs/paper.yaml)")
    parser.add_argument("--op", help="print this op's config only")
    args = parser.parse_args()
    try:
        ops = resolved(yaml.safe_load(args.profile.read_text()))
    except ConfigFieldError as exc:
        parser.exit(2, f"{args.profile}: {exc}\n")
    if args.op is not None:
        if args.op not in ops:
            parser.error(f"unknown op {args.op!r}; accepted: {list(ops)}")
        ops = {args.op: ops[args.op]}
    print(yaml.safe_dump({"ops": ops}, sort_keys=False), end="")


if __name__ == "__main__":
    main()
