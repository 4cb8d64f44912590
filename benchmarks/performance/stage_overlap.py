"""Does running two pieces of `make run` at once use this machine better than one at a time?

Two measurements, each in fresh processes on the latest values of the mrdiff home
(`make run`):
- `--mappo-rows` rows of MAPPO (the profile's settings) and `--epochs` epochs of diffusion
  training (the profile's network, 2 threads, on the home's trajectories), first each
  alone, then both at once with MAPPO at each `--nice` level. `mappo_critic` does not
  depend on the chain before `diffusion_checkpoint`, so an executor could overlap them.
- `--plans` joint plans of `--methods` on `team16` in one batch, at 2 torch threads alone,
  then in two 1-thread processes at once (each the same batch): whether the plans are
  identical to the bit, and the throughput of the two processes against the one.
Prints each time and ratio; the last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.stage_overlap [--mappo-rows 100000] [--epochs 5]
     [--nice 0 10 19] [--plans 4] [--methods baseline guided collision_cost]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks.common import (
    argument_parser,
    module_command,
    short_mappo_config,
    stored,
    team16_plans,
)


def mappo_child(rows: int) -> dict:
    from mrdiff.rl.mappo import train_mappo

    begin = time.perf_counter()
    train_mappo(short_mappo_config(rows))
    return {"seconds": time.perf_counter() - begin}


def diffusion_child(epochs: int) -> dict:
    from mrdiff.diffusion.model import DiffusionConfig
    from mrdiff.diffusion.training import train_diffusion

    table = stored("trajectories")
    begin = time.perf_counter()
    train_diffusion(table, dataclasses.replace(DiffusionConfig(), epochs=epochs))
    return {"seconds": time.perf_counter() - begin}


def plans_child(threads: int, plans: int, methods: list[str], save: str) -> dict:
    seconds, table = team16_plans(methods, plans, threads)
    table.to_parquet(save)
    return {"seconds": seconds}


def child(args) -> None:
    if args.child == "mappo":
        result = mappo_child(args.mappo_rows)
    elif args.child == "diffusion":
        result = diffusion_child(args.epochs)
    else:
        result = plans_child(args.threads, args.plans, args.methods, args.save)
    print(json.dumps(result))


def start(args, kind: str, *, nice: int = 0, threads: int = 2, save: str = ""):
    command = module_command(__spec__.name, "--child", kind, "--mappo-rows", args.mappo_rows)
    command += ["--epochs", str(args.epochs), "--plans", str(args.plans), "--threads", str(threads)]
    command += ["--methods", *args.methods, "--save", save]
    return subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=(lambda: os.nice(nice)) if nice else None,
    )


def seconds_of(*processes) -> list[float]:
    out = []
    for process in processes:
        stdout, _ = process.communicate()
        if process.returncode != 0:
            raise RuntimeError(f"a measurement failed (exit {process.returncode})")
        out.append(json.loads(stdout.strip().splitlines()[-1])["seconds"])
    return out


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--mappo-rows", type=int, default=100_000)
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--nice", type=int, nargs="*", default=[0, 10, 19])
    parser.add_argument("--plans", type=int, default=4, help="team16 plans a batch (0: none)")
    parser.add_argument("--methods", nargs="+", default=["baseline", "guided", "collision_cost"])
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=int, default=2, help=argparse.SUPPRESS)
    parser.add_argument("--save", default="", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(args)
    result = {}
    if args.mappo_rows and args.epochs:
        (mappo,) = seconds_of(start(args, "mappo"))
        (diffusion,) = seconds_of(start(args, "diffusion"))
        print(
            f"alone: MAPPO {args.mappo_rows} rows {mappo:.1f} s, "
            f"{args.epochs} epochs {diffusion:.1f} s"
        )
        result["alone"] = {"mappo_s": mappo, "diffusion_s": diffusion}
        for nice in args.nice:
            m, d = seconds_of(start(args, "mappo", nice=nice), start(args, "diffusion"))
            print(
                f"together, MAPPO at nice {nice}: MAPPO {m:.1f} s ({m / mappo:.2f}x), "
                f"diffusion {d:.1f} s ({d / diffusion:.2f}x)"
            )
            result[f"nice_{nice}"] = {"mappo_s": m, "diffusion_s": d}
    if args.plans:
        import pandas as pd

        with tempfile.TemporaryDirectory() as tmp:
            paths = [str(Path(tmp) / f"plans_{k}.parquet") for k in range(3)]
            (one,) = seconds_of(start(args, "plans", threads=2, save=paths[0]))
            a, b = seconds_of(*(start(args, "plans", threads=1, save=p) for p in paths[1:]))
            tables = [pd.read_parquet(p)[["x", "y"]].to_numpy() for p in paths]
            same = all((t == tables[0]).all() for t in tables[1:])
        throughput = 2 * one / max(a, b)
        print(
            f"team16, {args.plans} plans of {args.methods}: one 2-thread process {one:.1f} s; "
            f"two 1-thread processes at once {a:.1f} / {b:.1f} s ({throughput:.2f}x the "
            f"throughput); plans identical: {same}"
        )
        result["plans"] = {"two_threads_s": one, "one_thread_s": [a, b], "identical": same}
        result["plans"]["throughput_ratio"] = throughput
    print(json.dumps(result))


if __name__ == "__main__":
    main()
