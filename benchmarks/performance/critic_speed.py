"""The set critic's value and gradient over joint plans: the guide's cost, three ways.

The MAPPO guide evaluates V(X) = mean_t V_phi(s_t) and its gradient on every ascent step of
every guided step; at 16 robots it is most of a guided plan's time. This times one value and
gradient of an untrained SetCritic (the cost does not depend on its weights) over --repeats
joint plans of --robots robots and 176 states, robots spread --spread m around the origin:
with the neighbourhood's written gradient (the critic's own), and, in alternating rounds,
with the same features left to plain autograd (`benchmarks.common.reference_neighbourhood`,
the critic's earlier code); with --compile, also with the team value under torch.compile
(the first call's compile time printed apart). Each with the largest gradient difference from the
written one. Also the seconds of torch.exp over 18M arguments inside and below float32's
normal range (the basis's clamp).

Run: .venv/bin/python -m benchmarks.performance.critic_speed [--repeats 50] [--robots 16]
     [--compile]
"""

from __future__ import annotations

import time

import torch

from benchmarks.common import HORIZON, argument_parser, mean_seconds, reference_neighbourhood
from mrdiff.critics.joint import trajectory_value
from mrdiff.critics.team import SetCritic, SetValueNet


def seconds(step, runs: int) -> float:
    """Mean seconds of step() over runs calls, after one warm-up call."""
    return mean_seconds(step, runs, warmup=1)


def exp_seconds(low: float, high: float) -> float:
    arguments = torch.empty(18_000_000).uniform_(low, high)
    return seconds(lambda: torch.exp(arguments), 5)


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--robots", type=int, default=16)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--spread", type=float, default=3.0, help="robots' spread (m)")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)  # as guided_plans samples
    torch.manual_seed(0)
    critic = SetCritic()
    shape = (args.repeats, args.robots, HORIZON, 2)
    positions = (torch.randn(shape) * args.spread).requires_grad_(True)
    target, offsets = torch.zeros(2), torch.randn(args.robots, 2)

    def value_and_gradient() -> torch.Tensor:
        value = trajectory_value(critic, positions, target, offsets).sum()
        return torch.autograd.grad(value, positions)[0]

    written_fn = SetValueNet._neighbourhood
    plain_fn = reference_neighbourhood
    reference = value_and_gradient()
    times = {"written": [], "autograd": []}
    for _ in range(args.runs):
        for name, fn in (("written", written_fn), ("autograd", plain_fn)):
            SetValueNet._neighbourhood = fn
            times[name].append(seconds(value_and_gradient, 1))
    SetValueNet._neighbourhood = plain_fn
    plain_gradient = value_and_gradient()
    SetValueNet._neighbourhood = written_fn
    eager, plain = min(times["written"]), min(times["autograd"])
    print(
        f"{args.repeats} plans x {args.robots} robots x {HORIZON} states, spread "
        f"{args.spread} m, {args.threads} threads: {eager:.3f} s a value and gradient with the "
        f"written gradient, {plain:.3f} s with autograd's ({plain / eager:.2f}x; best of "
        f"{args.runs}), largest gradient difference "
        f"{(reference - plain_gradient).abs().max().item():.1e}"
    )
    inside, below = exp_seconds(-87.0, 0.0), exp_seconds(-300.0, -88.0)
    print(
        f"torch.exp of 18M arguments: {inside:.4f} s in [-87, 0], {below:.4f} s in "
        f"[-300, -88] ({below / inside:.0f}x)"
    )
    if args.compile:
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
