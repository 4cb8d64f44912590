"""Where a diffusion training step of the paper profile goes, and the levers tried on it.

From code with the paper profile (configs/paper.yaml), random data (the cost does not depend
on it), --threads torch threads, every variant timed in alternating rounds in this process:
- the optimiser: Adam looping over tensors (CPU's default), `foreach=True` and `fused=True`,
  each from the same initial weights, with the largest weight difference from the loop's
  after the timed steps;
- with --compile, the U-Net under torch.compile (the first step's compile time apart);
- the step's time by operator kind (convolutions, Mish, GroupNorm, the optimiser and EMA,
  the rest), from torch.profiler;
- each of the U-Net's convolution shapes, forward and backward, in torch's conv1d (mkldnn)
  and as an im2col GEMM (unfold, then one addmm), with their GFLOP/s.
The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.training_step [--steps 30] [--rounds 3] [--compile]
"""

from __future__ import annotations

import copy
import json
import time

import torch
import torch.nn.functional as F
from torch.profiler import ProfilerActivity, profile

from benchmarks.common import argument_parser, diffusion_profile, mean_seconds
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.diffusion.training import train_step

OPTIMISERS = {"loop": {"foreach": False}, "foreach": {"foreach": True}, "fused": {"fused": True}}
KINDS = {
    "convolution": ("convolution", "conv1d"),
    "mish": ("mish",),
    "group_norm": ("group_norm",),
    "optimiser_and_ema": ("adam", "lerp", "addcdiv", "addcmul", "sqrt", "_foreach", "fused"),
}


def build(seed: int = 0) -> TrajectoryDiffusion:
    config, horizon, _ = diffusion_profile()
    torch.manual_seed(seed)
    return TrajectoryDiffusion(config, horizon, torch.full((2,), -12.0), torch.full((2,), 12.0))


def trainer(options: dict, compiled: bool = False):
    """A step function of a fresh model (the same initial weights every time) and its model."""
    model = build()
    if compiled:
        model.model = torch.compile(model.model, dynamic=False)
    optimizer = torch.optim.Adam(model.model.parameters(), lr=1e-3, **options)
    ema = copy.deepcopy(build().model).requires_grad_(False)
    generator = torch.Generator().manual_seed(0)
    x0 = torch.rand(32, model.length, model.state_dim, generator=generator) * 2 - 1
    cond = torch.rand(32, 4, generator=generator) * 2 - 1
    return (lambda: train_step(model, ema, optimizer, x0, cond, generator)), model


def by_kind(step, steps: int) -> dict:
    """Milliseconds a step per operator kind (self CPU time)."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            step()
    totals = dict.fromkeys([*KINDS, "rest"], 0.0)
    for event in prof.key_averages():
        if not event.key.startswith("aten::") and "Optimizer" not in event.key:
            continue
        name = event.key.lower()
        kind = next((k for k, words in KINDS.items() if any(w in name for w in words)), "rest")
        totals[kind] += event.self_cpu_time_total / 1000 / steps
    return totals


def im2col_conv(x, weight, bias):
    batch, channels, length = x.shape
    out, _, kernel = weight.shape
    cols = F.pad(x, (kernel // 2, kernel // 2)).unfold(2, kernel, 1)  # [B, C, L, K]
    cols = cols.permute(0, 2, 1, 3).reshape(batch * length, channels * kernel)
    y = torch.addmm(bias, cols, weight.reshape(out, channels * kernel).t())
    return y.view(batch, length, out).transpose(1, 2)


def conv_shapes(model: TrajectoryDiffusion) -> list[tuple]:
    """(batch, c_in, c_out, length, kernel, input needs a gradient) of each conv of a step."""
    seen, shapes = set(), []
    hooks = []

    def record(module, inputs, output):
        x = inputs[0]
        key = (x.shape[0], module.in_channels, module.out_channels, x.shape[2])
        key += (module.kernel_size[0], x.requires_grad)
        if key not in seen and module.stride == (1,):
            seen.add(key)
            shapes.append(key)

    for module in model.model.modules():
        if isinstance(module, torch.nn.Conv1d):
            hooks.append(module.register_forward_hook(record))
    x0, cond = torch.rand(32, model.length, model.state_dim) * 2 - 1, torch.rand(32, 4) * 2 - 1
    model.loss(x0, cond).backward()
    for hook in hooks:
        hook.remove()
    return shapes


def conv_rates(shapes: list[tuple], calls: int) -> list[dict]:
    rows = []
    for batch, c_in, c_out, length, kernel, input_grad in shapes:
        x = torch.randn(batch, c_in, length, requires_grad=input_grad)
        weight = torch.randn(c_out, c_in, kernel, requires_grad=True)
        bias = torch.randn(c_out, requires_grad=True)
        grad = torch.ones(batch, c_out, length)
        flops = 2 * batch * c_out * c_in * kernel * length * (3 if input_grad else 2)
        row = {"shape": f"b{batch} {c_in}->{c_out} L{length} k{kernel}", "input_grad": input_grad}
        native = lambda x, w, b, pad=kernel // 2: F.conv1d(x, w, b, padding=pad)  # noqa: E731
        for name, conv in (("conv1d", native), ("im2col", im2col_conv)):
            for _ in range(5):
                conv(x, weight, bias).backward(grad)
            begin = time.perf_counter()
            for _ in range(calls):
                conv(x, weight, bias).backward(grad)
            seconds = (time.perf_counter() - begin) / calls
            row[f"{name}_us"] = seconds * 1e6
            row[f"{name}_gflops"] = flops / seconds / 1e9
        rows.append(row)
    return rows


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=30, help="timed steps a variant a round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--conv-calls", type=int, default=200)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    parser.add_argument("--quick", action="store_true", help="a smoke run")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.rounds, args.conv_calls = 2, 1, 3
    torch.set_num_threads(args.threads)
    variants = {name: trainer(options) for name, options in OPTIMISERS.items()}
    compile_s = None
    if args.compile:
        step, _ = variants["compiled"] = trainer(OPTIMISERS["foreach"], compiled=True)
        begin = time.perf_counter()
        step()
        compile_s = time.perf_counter() - begin
    for step, _ in variants.values():
        step()  # one-off allocations
    seconds = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, (step, _) in variants.items():
            seconds[name].append(mean_seconds(step, args.steps))
    steps_taken = 1 + args.rounds * args.steps + (1 if args.compile else 0)
    loop = variants["loop"][1].model.state_dict()
    result = {"threads": args.threads, "steps_compared": steps_taken, "compile_s": compile_s}
    print(f"training step of the paper profile, batch 32, {args.threads} threads:")
    for name, (_, model) in variants.items():
        state = model.model.state_dict()
        gap = max((state[k].float() - v.float()).abs().max().item() for k, v in loop.items())
        if name == "compiled":  # its steps started one later: not the same trajectory
            gap = None
        best = min(seconds[name])
        result[name] = {"step_ms": 1000 * best, "weight_gap_to_loop": gap}
        gap_text = "" if gap is None else f", weights within {gap:.1e} of the loop's"
        print(f"  Adam {name:8} {1000 * best:6.1f} ms a step (best of {args.rounds}){gap_text}")
    kinds = by_kind(variants["fused"][0], max(2, args.steps // 3))
    result["fused_step_ms_by_kind"] = kinds
    print(
        "  the fused step by operator kind: "
        + ", ".join(f"{k} {v:.1f} ms" for k, v in kinds.items())
    )
    rows = conv_rates(conv_shapes(variants["fused"][1]), args.conv_calls)
    result["convolutions"] = rows
    print("  each convolution shape, forward and backward: conv1d against im2col")
    for row in rows:
        print(
            f"    {row['shape']:24} input grad {str(row['input_grad']):5} "
            f"conv1d {row['conv1d_us']:6.0f} us ({row['conv1d_gflops']:5.1f} GFLOP/s)  "
            f"im2col {row['im2col_us']:6.0f} us ({row['im2col_gflops']:5.1f} GFLOP/s)"
        )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
