"""Plan time and peak memory of one joint plan against the team size N.

On the latest diffusion_checkpoint and mappo_critic of the mrdiff home (`make run`; the
critic must be the set critic, `critic: set`). For each N, a team of N robots on a 1 m grid
crosses the paper maze from (-10, -10) to (10, 10) (the time does not depend on where the
robots go); one repeat, 256 DDPM steps, the profile's guidance. Each N and method runs in a
fresh subprocess: the memory is the peak resident set during its first plan (sampled every
2 ms) minus the resident set before it, and the time the median of --runs plans after that
first one.
Prints a table, a least-squares line t = a + b N per method with its R^2, the per-robot
time t / N, and, last, one JSON line; --out writes the figure.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python -m benchmarks.performance.planning_scale
     [--sizes 2 4 8 16 32] [--runs 3] [--threads 2] [--out docs/planning_scale.png]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import threading
from pathlib import Path

import numpy as np

from benchmarks.common import (
    argument_parser,
    grid_team,
    latest_models,
    median_seconds,
    module_command,
)

METHODS = ("baseline", "guided", "guided_clearance")
SPACING = 1.0


def resident_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


class PeakResident:
    """The largest resident set (MB) seen by a sampling thread while the block runs."""

    def __enter__(self):
        self.peak, self._stop = resident_mb(), threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(0.002):
            self.peak = max(self.peak, resident_mb())

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, resident_mb())


def measure(n: int, method: str, runs: int, threads: int) -> dict:
    """One team size and method, in this process: peak extra MB of the first plan, median
    seconds of the next `runs`."""
    from mrdiff.planning.methods import PlanningConfig
    from mrdiff.planning.planner import plan_scenario

    model, critic = latest_models()
    scenario = grid_team(n, SPACING)
    critic.check_team(n)
    config = PlanningConfig(methods=(method,), repeats=1, seed=1, torch_threads=threads)
    before = resident_mb()
    with PeakResident() as memory:
        plan_scenario(model, critic, scenario, config)
    # The plan above was the warm-up.
    seconds = median_seconds(lambda: plan_scenario(model, critic, scenario, config), runs, warmup=0)
    return {f"{method}_s": seconds, f"{method}_peak_mb": memory.peak - before}


def fit(sizes, values) -> dict:
    """Least-squares t = a + b N and its R^2."""
    x, y = np.asarray(sizes, float), np.asarray(values, float)
    b, a = np.polyfit(x, y, 1)
    residual = y - (a + b * x)
    r2 = 1 - residual.var() / y.var() if y.var() > 0 else 1.0
    return {"intercept": float(a), "slope": float(b), "r2": float(r2)}


def plot(rows: list[dict], fits: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = [r["n"] for r in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for method in METHODS:
        line = left.plot(sizes, [r[f"{method}_s"] for r in rows], "o", label=method)
        f = fits[method]
        grid = np.linspace(0, max(sizes), 50)
        left.plot(grid, f["intercept"] + f["slope"] * grid, "--", color=line[0].get_color())
        right.plot(sizes, [r[f"{method}_peak_mb"] for r in rows], "o-", label=method)
    left.set(xlabel="robots N", ylabel="s per joint plan", title="plan time (dashed: a + b N)")
    right.set(xlabel="robots N", ylabel="MB", title="peak memory above the loaded models")
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--one", nargs=2, help=argparse.SUPPRESS)  # N, method: a subprocess
    args = parser.parse_args()
    if args.one is not None:
        n, method = args.one
        print(json.dumps(measure(int(n), method, args.runs, args.threads)))
        return
    rows = []
    for n in args.sizes:
        row = {"n": n}
        for method in METHODS:
            command = module_command(__spec__.name, "--one", n, method)
            command += ["--runs", str(args.runs), "--threads", str(args.threads)]
            done = subprocess.run(command, check=True, capture_output=True, text=True)
            row |= json.loads(done.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(f"N = {n}: done", flush=True)
    print(
        f"\none joint plan, 256 DDPM steps, {args.threads} torch threads (median of {args.runs}):"
    )
    print(f"{'N':>3}" + "".join(f" {m + ' s':>18} {'MB':>6} {'s / N':>6}" for m in METHODS))
    for r in rows:
        cells = "".join(
            f" {r[f'{m}_s']:18.2f} {r[f'{m}_peak_mb']:6.0f} {r[f'{m}_s'] / r['n']:6.2f}"
            for m in METHODS
        )
        print(f"{r['n']:>3}{cells}")
    fits = {m: fit([r["n"] for r in rows], [r[f"{m}_s"] for r in rows]) for m in METHODS}
    for method, f in fits.items():
        print(f"{method}: t = {f['intercept']:.2f} s + {f['slope']:.3f} s x N, R^2 = {f['r2']:.3f}")
    if args.out:
        plot(rows, fits, args.out)
        print(f"figure: {args.out}")
    print(json.dumps({"rows": rows, "fits": fits}))


if __name__ == "__main__":
    main()
