"""What flushing subnormal floats to zero (`mrdiff.numerics.flush_subnormals`) buys.

Each measurement runs twice in fresh processes, once without the flush and once with it (a
process cannot switch it off again without slowing down; docs/decisions.md): the set
critic's neighbourhood features of 16-robot teams with their gradient (--states team
states, untrained weights); with --mappo ROWS, MAPPO's training on the paper profile's
settings for that many rows, whose weights are compared for bit equality; with --plans R,
R `guided_profiled` joint plans of `team16` with the profile's settings (one batch, after a
one-plan warm-up), on the latest diffusion_checkpoint and mappo_critic of the mrdiff home
(`make run`), whose plans are compared. Prints the seconds and their ratio; the last line
printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.subnormals [--states 1760] [--mappo 200000]
     [--plans 5]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import torch

from benchmarks.common import (
    argument_parser,
    module_command,
    short_mappo_config,
    team16_plans,
    team_states,
    timed_features,
)
from mrdiff.numerics import flush_subnormals


def neighbourhood_seconds(states: int, rounds: int = 10) -> float:
    from mrdiff.critics.team import SetValueNet

    torch.manual_seed(0)
    torch.set_num_threads(2)
    net = SetValueNet()
    seconds, _ = timed_features(net._neighbourhood, *team_states(states, 16), rounds)
    return seconds


def mappo_seconds(rows: int, save: str) -> float:
    from mrdiff.rl.mappo import train_mappo

    begin = time.perf_counter()
    stored = train_mappo(short_mappo_config(rows))
    seconds = time.perf_counter() - begin
    torch.save({"critic": stored["critic_state_dict"], "actor": stored["actor_state_dict"]}, save)
    return seconds


def plans_seconds(repeats: int, save: str) -> float:
    """Seconds of `repeats` guided_profiled plans of team16 (attempts 1), plans saved."""
    seconds, plans = team16_plans(["guided_profiled"], repeats)
    torch.save(torch.tensor(plans[["x", "y"]].to_numpy()), save + ".plans")
    return seconds


def child(args) -> None:
    """One measurement in this process, printed as JSON. plan_scenario flushes subnormals
    itself, so the plain plans run with flush_subnormals made a no-op."""
    import mrdiff.planning.planner

    if args.flush:
        flush_subnormals()
    else:
        mrdiff.planning.planner.flush_subnormals = lambda: None
    result = {"neighbourhood_s": neighbourhood_seconds(args.states)}
    if args.mappo:
        result["mappo_s"] = mappo_seconds(args.mappo, args.save)
    if args.plans:
        result["plans_s"] = plans_seconds(args.plans, args.save)
    print(json.dumps(result))


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--states", type=int, default=1760, help="team states (10 plans x 176)")
    parser.add_argument("--mappo", type=int, default=0, help="MAPPO rows to train (0: none)")
    parser.add_argument("--plans", type=int, default=0, help="team16 plans (0: none)")
    parser.add_argument("--flush", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--save", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.save is not None:
        return child(args)
    with tempfile.TemporaryDirectory() as tmp:
        results = {}
        for flush in (False, True):
            save = str(Path(tmp) / f"weights_{flush}.pt")
            command = module_command(
                __spec__.name, "--states", args.states, "--mappo", args.mappo, "--plans", args.plans
            )
            command += ["--save", save] + (["--flush"] if flush else [])
            out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
            results[flush] = json.loads(out.strip().splitlines()[-1])
        summary = {}
        for key in results[False]:
            plain, flushed = results[False][key], results[True][key]
            summary[key] = {"plain": plain, "flushed": flushed, "ratio": plain / flushed}
            print(f"{key}: {plain:.4f} s plain, {flushed:.4f} s flushed, {plain / flushed:.2f}x")
        if args.mappo:
            a, b = (torch.load(Path(tmp) / f"weights_{f}.pt") for f in (False, True))
            same = all(torch.equal(a[p][k], b[p][k]) for p in a for k in a[p])
            summary["mappo_weights_identical"] = same
            print(f"MAPPO weights identical: {same}")
        if args.plans:
            a, b = (torch.load(Path(tmp) / f"weights_{f}.pt.plans") for f in (False, True))
            summary["plans_identical"] = torch.equal(a, b)
            print(f"plans identical: {summary['plans_identical']}")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
