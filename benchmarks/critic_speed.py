"""The set critic's value and gradient over joint plans: the guide's cost, eager and compiled.

The MAPPO guide evaluates V(X) = mean_t V_phi(s_t) and its gradient on every ascent step of
every guided step; at 16 robots it is most of a guided plan's time. This times one value and
gradient of an untrained SetCritic (the cost does not depend on its weights) over --repeats
joint plans of --robots robots and 176 states, eagerly and, with --compile, with the
critic's team value under torch.compile (the first call's compile time printed apart), and
the largest difference of the two gradients.

Run: .venv/bin/python benchmarks/critic_speed.py [--repeats 50] [--robots 16] [--compile]
"""

from __future__ import annotations

import argparse
import time

import torch

from mrdiff.critic import trajectory_value
from mrdiff.set_critic import SetCritic

HORIZON = 176


def seconds(step, runs: int) -> float:
    """Mean seconds of step() over runs calls, after one warm-up call."""
    step()
    begin = time.perf_counter()
    for _ in range(runs):
        step()
    return (time.perf_counter() - begin) / runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--robots", type=int, default=16)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    critic = SetCritic()
    positions = (torch.randn(args.repeats, args.robots, HORIZON, 2) * 3).requires_grad_(True)
    target, offsets = torch.zeros(2), torch.randn(args.robots, 2)

    def value_and_gradient() -> torch.Tensor:
        value = trajectory_value(critic, positions, target, offsets).sum()
        return torch.autograd.grad(value, positions)[0]

    eager = seconds(value_and_gradient, args.runs)
    print(
        f"{args.repeats} plans x {args.robots} robots x {HORIZON} states, {args.threads} "
        f"threads: eager {eager:.3f} s a value and gradient"
    )
    if args.compile:
        reference = value_and_gradient()
        critic.net.team_value = torch.compile(critic.net.team_value, dynamic=False)
        begin = time.perf_counter()
        compiled_gradient = value_and_gradient()
        first = time.perf_counter() - begin
        compiled = seconds(value_and_gradient, args.runs)
        gap = (reference - compiled_gradient).abs().max().item()
        print(
            f"torch.compile: {compiled:.3f} s ({eager / compiled:.2f}x eager), first call "
            f"{first:.1f} s, largest gradient difference {gap:.1e}"
        )


if __name__ == "__main__":
    main()
