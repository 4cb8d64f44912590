"""Train one diffusion variant on the latest `trajectories` and print the plan-quality
check's figures on its held-out pairs, without touching the pipeline's state.

Every variant in docs/decisions.md ("The paper's experiment as the paper ran it") was
measured with this script. Keys are `DiffusionConfig` fields, values YAML (lists for tuples),
e.g.

  MRDIFF_HOME=.mrdiff DAGSTER_HOME=.mrdiff/dagster .venv/bin/python \\
      benchmarks/diffusion_variants.py epochs=40 end_weight=1 torch_threads=1

`save=PATH` also writes the checkpoint there. Prints the training time and the quality
(the maze and pairs of the paper profile's check: 400 pairs, seed 20261218; the variants
of docs/decisions.md were compared on its earlier 100 pairs, seed 7777), and, last, one
JSON line.
"""

from __future__ import annotations

import json
import sys
import time

import dagster as dg
import torch
import yaml

from mrdiff.diffusion.model import DiffusionConfig, train_diffusion
from mrdiff.maze import load_maze
from pipeline.assets.diffusion import DiffusionStageConfig, held_out_quality
from pipeline.storage import load_latest


def variant(arguments: list[str]) -> DiffusionConfig:
    """The paper profile's DiffusionConfig with key=value overrides."""
    fields = {**DiffusionStageConfig().to_library().__dict__, "columns": None}
    for argument in arguments:
        key, _, raw = argument.partition("=")
        if key not in fields:
            raise SystemExit(f"unknown DiffusionConfig field {key!r}; fields: {sorted(fields)}")
        value = yaml.safe_load(raw)
        fields[key] = tuple(value) if isinstance(value, list) else value
    return DiffusionConfig(**fields)


def main(arguments: list[str]) -> None:
    save = [a.partition("=")[2] for a in arguments if a.startswith("save=")]
    arguments = [a for a in arguments if not a.startswith("save=")]
    config = variant(arguments)
    torch.set_num_threads(config.torch_threads)  # sampling too, not only training
    table = load_latest(dg.DagsterInstance.get(), "trajectories")
    begin = time.perf_counter()

    def log(step: int, metrics: dict) -> None:
        if "epoch" in metrics:
            print(f"  epoch {metrics['epoch']}: loss {metrics['epoch_loss']:.4f}, "
                  f"{metrics['seconds']:.0f} s", flush=True)  # fmt: skip

    model, info = train_diffusion(table, config, log)
    seconds = time.perf_counter() - begin
    stage = DiffusionStageConfig()
    quality, _ = held_out_quality(model, load_maze(stage.maze), stage.eval_pairs, stage.eval_seed)
    print(f"variant {' '.join(arguments) or '(paper profile)'}: trained in {seconds:.0f} s")
    print(f"final epoch loss {info['epoch_loss'][-1]:.4f}")
    for key, value in quality.items():
        print(f"  {key:22s} {value:.4f}")
    if save:
        torch.save(model.checkpoint(), save[0])
    print(json.dumps({"variant": arguments, "train_seconds": seconds, **quality}))


if __name__ == "__main__":
    main(sys.argv[1:])
