"""The denoising network's call in sampling: the module against its frozen TorchScript trace.

A plan is 256 sequential calls of the U-Net, so at a lone plan's few rows each call's fixed
costs, not its arithmetic, set the plan's time. From code with the paper profile, untrained
weights (the time does not depend on them): the seconds of one call at --rows rows, the
module (`model.model`) and the frozen trace the sampler uses (`model.sampling_network`),
in alternating rounds, with whether their outputs are equal to the bit; then whole
unguided plans of 4 and 16 robots both ways; then where a 4-row call's time goes by operator
(torch.profiler), and each convolution shape of that call by three implementations:
oneDNN's (torch's default), torch's native one (mkldnn off) and an im2col matrix product.
Native convolutions are not the sampler's: a row's plan would then depend on how many rows
share its batch (docs/decisions.md).
The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.sampling_call [--rows 4 16 160 800] [--threads 2]
"""

from __future__ import annotations

import json
import time

import torch
import torch.nn.functional as F
from torch.profiler import profile

from benchmarks.common import argument_parser, best_seconds, diffusion_profile
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.numerics import flush_subnormals

NATIVE_ROWS = 8
"""Plans of at most this many robots are also timed on native convolutions, and calls of up
to 4x as many rows (from 16 rows on torch takes NNPACK there, 10x slower than oneDNN)."""


def inputs(model: TrajectoryDiffusion, rows: int):
    g = torch.Generator().manual_seed(rows)
    x = torch.randn(rows, model.length, model.state_dim, generator=g)
    t = torch.randint(0, model.config.n_steps, (rows,), generator=g)
    return x, t, torch.randn(rows, 4, generator=g)


def call_times(model: TrajectoryDiffusion, rows: int) -> dict:
    """One call: the module, its frozen trace, and the trace on native convolutions."""
    x, t, cond = inputs(model, rows)
    frozen = model.sampling_network(x, t, cond)

    def native() -> torch.Tensor:
        with torch.backends.mkldnn.flags(enabled=False):
            return frozen(x, t, cond)

    calls, best = max(20, 2000 // rows), {}
    for _ in range(2):  # alternating, so that a slow spell of the machine hits each
        for name, fn in (
            ("module", lambda: model.model(x, t, cond)),
            ("frozen", lambda: frozen(x, t, cond)),
            ("native", native),
        ):
            if name == "native" and rows > 4 * NATIVE_ROWS:
                continue  # 10-50x slower there
            best[name] = min(best.get(name, float("inf")), best_seconds(fn, calls))
    equal = torch.equal(model.model(x, t, cond), frozen(x, t, cond))
    return {"rows": rows, **{f"{k}_ms": 1e3 * v for k, v in best.items()}, "equal": equal}


def plan_times(model: TrajectoryDiffusion, robots: int) -> dict:
    """One unguided plan three ways: the module, the sampler's frozen network, and that on
    native convolutions (at most NATIVE_ROWS rows)."""
    g = torch.Generator().manual_seed(robots)
    starts = torch.rand(robots, 2, generator=g) * 20 - 10
    goals = torch.rand(robots, 2, generator=g) * 20 - 10
    names = ("frozen", "module") + (("native",) if robots <= NATIVE_ROWS else ())
    seconds, plans = {}, {}
    for name in names * 2:
        begin = time.perf_counter()
        if name == "module":  # the sampler then calls the module itself
            model.sampling_network = lambda x, t, cond: model.model
        with torch.backends.mkldnn.flags(enabled=name != "native"):
            plans[name] = model.sample(starts, goals, seed=0)
        seconds[name] = min(seconds.get(name, float("inf")), time.perf_counter() - begin)
        model.__dict__.pop("sampling_network", None)
    return {
        "robots": robots,
        **{f"{k}_s": v for k, v in seconds.items()},
        "frozen_equal": torch.equal(plans["frozen"], plans["module"]),
    }


def operator_split(model: TrajectoryDiffusion, rows: int) -> dict:
    """Milliseconds of one frozen call by operator kind, from 50 profiled calls."""
    x, t, cond = inputs(model, rows)
    frozen = model.sampling_network(x, t, cond)
    frozen(x, t, cond)
    with profile() as prof:
        for _ in range(50):
            frozen(x, t, cond)
    split: dict[str, float] = {}
    for event in prof.key_averages():
        kind = event.key.removeprefix("aten::")
        kind = "convolution" if "convolution" in kind else kind
        split[kind] = split.get(kind, 0.0) + event.self_cpu_time_total / 50 / 1e3
    top = sorted(split.items(), key=lambda item: -item[1])[:6]
    return {"rows": rows, "total_ms": sum(split.values()), **dict(top)}


def im2col_conv(x, weight, bias, padding):
    """conv1d as one matrix product over the unfolded input (stride 1)."""
    batch, channels, length = x.shape
    out, _, kernel = weight.shape
    columns = F.pad(x, (padding, padding)).unfold(2, kernel, 1)  # [B, C, L, k]
    columns = columns.permute(1, 3, 0, 2).reshape(channels * kernel, batch * length)
    result = torch.addmm(bias[:, None], weight.reshape(out, -1), columns)
    return result.reshape(out, batch, length).transpose(0, 1)


def convolution_shapes(model: TrajectoryDiffusion, rows: int) -> list[dict]:
    """Each distinct stride-1 convolution of one call at `rows` rows, three ways (us)."""
    seen: dict[tuple, torch.nn.Conv1d] = {}

    def record(conv, args, out) -> None:
        if conv.stride[0] == 1:
            key = (tuple(args[0].shape), conv.out_channels, conv.kernel_size[0])
            seen.setdefault(key, conv)

    convs = [m for m in model.model.modules() if isinstance(m, torch.nn.Conv1d)]
    hooks = [conv.register_forward_hook(record) for conv in convs]
    model.model(*inputs(model, rows))
    for hook in hooks:
        hook.remove()
    shapes = []
    for (shape, out, kernel), conv in sorted(seen.items()):
        times = three_ways(torch.randn(shape), conv.weight, conv.bias, kernel // 2)
        shapes.append({"input": list(shape), "out": out, "kernel": kernel, **times})
    return shapes


def three_ways(x, weight, bias, pad: int) -> dict:
    """Microseconds of one stride-1 conv1d: oneDNN's, torch's native, im2col."""
    onednn = best_seconds(lambda: F.conv1d(x, weight, bias, padding=pad), 300)
    with torch.backends.mkldnn.flags(enabled=False):
        native = best_seconds(lambda: F.conv1d(x, weight, bias, padding=pad), 300)
    im2col = best_seconds(lambda: im2col_conv(x, weight, bias, pad), 300)
    return {"onednn_us": 1e6 * onednn, "native_us": 1e6 * native, "im2col_us": 1e6 * im2col}


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--rows", type=int, nargs="+", default=[4, 16, 160, 800])
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    flush_subnormals()  # as guided_plans runs
    config, horizon, _ = diffusion_profile()
    torch.manual_seed(0)
    model = TrajectoryDiffusion(config, horizon, torch.full((2,), -12.0), torch.full((2,), 12.0))
    model.model.eval()
    report = {"threads": args.threads}
    with torch.no_grad():
        print(
            "one U-Net call (ms): module, frozen trace (outputs equal to the bit?), the trace"
            " on native convolutions"
        )
        report["calls"] = [call_times(model, rows) for rows in args.rows]
        for r in report["calls"]:
            native = f"{r['native_ms']:7.2f}" if "native_ms" in r else "      -"
            print(
                f"  {r['rows']:>4} rows {r['module_ms']:7.2f} {r['frozen_ms']:7.2f}"
                f" ({r['equal']}) {native}"
            )
        print(
            "one unguided plan, 256 steps (s): the module, the frozen trace (plans equal to"
            " the bit?), the trace on native convolutions"
        )
        report["plans"] = [plan_times(model, robots) for robots in (4, 8, 16)]
        for r in report["plans"]:
            native = f"{r['native_s']:6.2f}" if "native_s" in r else "     -"
            print(
                f"  {r['robots']:>4} robots {r['module_s']:6.2f} {r['frozen_s']:6.2f}"
                f" ({r['frozen_equal']}) {native}"
            )
        split = operator_split(model, 4)
        report["split_4_rows"] = split
        print(
            "a frozen 4-row call by operator (ms): "
            + ", ".join(f"{k} {v:.2f}" for k, v in split.items() if k != "rows")
        )
        report["convolutions_4_rows"] = convolution_shapes(model, 4)
        print("its stride-1 convolutions (us): oneDNN, native, im2col")
        for c in report["convolutions_4_rows"]:
            print(
                f"  {str(c['input']):>15} -> {c['out']:>3} k{c['kernel']}"
                f"  {c['onednn_us']:6.0f} {c['native_us']:6.0f} {c['im2col_us']:6.0f}"
            )
    print(json.dumps(report))


if __name__ == "__main__":
    main()
