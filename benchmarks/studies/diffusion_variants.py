"""Train one diffusion variant on the latest `trajectories` and print the plan-quality
check's figures on its held-out pairs, without touching the pipeline's state.

Every variant in docs/decisions.md ("The paper's experiment as the paper ran it") was
measured with this script. Keys are `DiffusionConfig` fields, values YAML (lists for tuples),
e.g.

  MRDIFF_HOME=.mrdiff DAGSTER_HOME=.mrdiff/dagster .venv/bin/python \\
      -m benchmarks.studies.diffusion_variants epochs=40 end_weight=1 torch_threads=1

`save=PATH` also writes the checkpoint there; `pairs=N pairs_seed=S` evaluate on other
held-out pairs than the check's (a choice made on them does not tune on the check);
`checkpoint=PATH` evaluates a saved checkpoint instead of training one. Prints the training
time and the quality (by default the maze and pairs of the paper profile's check: 400
pairs, seed 20261218; the variants of docs/decisions.md were compared on its earlier 100
pairs, seed 7777), and, last, one JSON line.
"""

from __future__ import annotations

import json
import sys
import time

import torch
import yaml

from benchmarks.common import diffusion_stage, stored
from mrdiff.diffusion.model import DiffusionConfig, from_checkpoint
from mrdiff.diffusion.training import train_diffusion
from mrdiff.guidance.wall_safety import held_out_quality
from mrdiff.maze import load_maze


def variant(arguments: list[str]) -> DiffusionConfig:
    """The paper profile's DiffusionConfig with key=value overrides."""
    fields = {**diffusion_stage().to_library().__dict__, "columns": None}
    for argument in arguments:
        key, _, raw = argument.partition("=")
        if key not in fields:
            raise SystemExit(f"unknown DiffusionConfig field {key!r}; fields: {sorted(fields)}")
        value = yaml.safe_load(raw)
        fields[key] = tuple(value) if isinstance(value, list) else value
    return DiffusionConfig(**fields)


def main(arguments: list[str]) -> None:
    options = {"save", "pairs", "pairs_seed", "checkpoint"}
    given = {k: v for k, _, v in (a.partition("=") for a in arguments) if k in options}
    arguments = [a for a in arguments if a.partition("=")[0] not in options]
    config = variant(arguments)
    torch.set_num_threads(config.torch_threads)  # sampling too, not only training
    stage = diffusion_stage()
    pairs = int(given.get("pairs", stage.eval_pairs))
    pairs_seed = int(given.get("pairs_seed", stage.eval_seed))
    maze = load_maze(stage.maze)
    if "checkpoint" in given:
        model = from_checkpoint(torch.load(given["checkpoint"], weights_only=True))
        quality, _ = held_out_quality(model, maze, pairs, pairs_seed)
        print(json.dumps({"checkpoint": given["checkpoint"], **quality}))
        return
    table = stored("trajectories")
    begin = time.perf_counter()

    def log(step: int, metrics: dict) -> None:
        if "epoch" in metrics:
            print(f"  epoch {metrics['epoch']}: loss {metrics['epoch_loss']:.4f}, "
                  f"{metrics['seconds']:.0f} s", flush=True)  # fmt: skip

    model, info = train_diffusion(table, config, log)
    seconds = time.perf_counter() - begin
    quality, _ = held_out_quality(model, maze, pairs, pairs_seed)
    print(f"variant {' '.join(arguments) or '(paper profile)'}: trained in {seconds:.0f} s")
    print(f"final epoch loss {info['epoch_loss'][-1]:.4f}")
    for key, value in quality.items():
        print(f"  {key:22s} {value:.4f}")
    if "save" in given:
        torch.save(model.checkpoint(), given["save"])
    print(json.dumps({"variant": arguments, "train_seconds": seconds, **quality}))


if __name__ == "__main__":
    main(sys.argv[1:])
