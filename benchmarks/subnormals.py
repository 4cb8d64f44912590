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

Run: .venv/bin/python benchmarks/subnormals.py [--states 1760] [--mappo 200000] [--plans 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from mrdiff.numerics import flush_subnormals

sys.path.insert(0, str(Path(__file__).parent))  # the sibling benchmarks' helpers


def neighbourhood_seconds(states: int, rounds: int = 10) -> float:
    from critic_pairs import team_states, timed

    from mrdiff.set_critic import SetValueNet

    torch.manual_seed(0)
    torch.set_num_threads(2)
    net = SetValueNet()
    seconds, _ = timed(net._neighbourhood, *team_states(states, 16), rounds)
    return seconds


def short_mappo_config(rows: int):
    """The profile's MAPPO settings for `rows` rows, with a short evaluation."""
    from mrdiff.rl.mappo import MappoConfig

    config = MappoConfig()
    return dataclasses.replace(
        config,
        ppo=dataclasses.replace(config.ppo, total_steps=rows),
        eval_episodes=8,
        eval_team_sizes=(),
    )


def mappo_seconds(rows: int, save: str) -> float:
    from mrdiff.rl.mappo import train_mappo

    begin = time.perf_counter()
    stored = train_mappo(short_mappo_config(rows))
    seconds = time.perf_counter() - begin
    torch.save({"critic": stored["critic_state_dict"], "actor": stored["actor_state_dict"]}, save)
    return seconds


def team16_plans(methods: list[str], repeats: int, threads: int | None = None):
    """(seconds, plan table) of `repeats` plans of each of methods on team16 in one batch
    (attempts 1, the profile's settings, `threads` torch threads or the profile's), after a
    one-plan warm-up, on the latest diffusion_checkpoint and mappo_critic of the home."""
    from coordination_scale import batch_config, latest_models, profile_config

    from mrdiff.planning import load_scenario, plan_scenario

    model, critic = latest_models()
    scenario = load_scenario("team16")
    config = batch_config(profile_config(methods), methods, repeats, 0)
    config = dataclasses.replace(config, attempts=1)
    if threads is not None:
        config = dataclasses.replace(config, torch_threads=threads)
    plan_scenario(model, critic, scenario, batch_config(config, methods, 1, 0))  # warm-up
    begin = time.perf_counter()
    plans = plan_scenario(model, critic, scenario, config)
    return time.perf_counter() - begin, plans


def plans_seconds(repeats: int, save: str) -> float:
    """Seconds of `repeats` guided_profiled plans of team16 (attempts 1), plans saved."""
    seconds, plans = team16_plans(["guided_profiled"], repeats)
    torch.save(torch.tensor(plans[["x", "y"]].to_numpy()), save + ".plans")
    return seconds


def child(args) -> None:
    """One measurement in this process, printed as JSON. plan_scenario flushes subnormals
    itself, so the plain plans run with flush_subnormals made a no-op."""
    import mrdiff.planning

    if args.flush:
        flush_subnormals()
    else:
        mrdiff.planning.flush_subnormals = lambda: None
    result = {"neighbourhood_s": neighbourhood_seconds(args.states)}
    if args.mappo:
        result["mappo_s"] = mappo_seconds(args.mappo, args.save)
    if args.plans:
        result["plans_s"] = plans_seconds(args.plans, args.save)
    print(json.dumps(result))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
            command = [sys.executable, __file__, "--states", str(args.states), "--save", save]
            command += ["--mappo", str(args.mappo), "--plans", str(args.plans)]
            command += ["--flush"] if flush else []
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
