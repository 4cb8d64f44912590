"""The acceleration-limited timing search: milliseconds a call, against a reference version.

`mrdiff.coordination.accel_timing.accel_timing_index` is the model planner's re-timing of
one robot (a dynamic programme over time, arc and speed); a 32-robot problem calls it about
a thousand times. On seeded random lattices of the planner's size (176 steps, --points arc
points, speeds up to --top quanta, a share of points blocked), the seconds of one call
(the best of three rounds) and, with --reference FILE (another version of the module, e.g.
`git show REV:mrdiff/coordination/accel_timing.py > old.py`), that version's seconds in the
same run, alternating, and whether the two return the same indices on every lattice.
The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.accel_timing [--reference old.py]
"""

from __future__ import annotations

import importlib.util
import json

import numpy as np

from benchmarks.common import argument_parser, best_seconds, cpu_name
from mrdiff.coordination.accel_timing import accel_timing_index


def lattices(count: int, points: int, top: int, seed: int = 0):
    """`count` (lag, speed cap) pairs: costs in [0, 5) with ties, 2 % of cells blocked."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        lag = (rng.random((176, points + 1)) * 5).round(2)
        lag[rng.random(lag.shape) < 0.02] = np.inf
        out.append((lag, rng.integers(top // 2, top + 1, points + 1)))
    return out


def _same(a, b) -> bool:
    """Both None, or the same indices."""
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


def load_reference(path: str):
    spec = importlib.util.spec_from_file_location("reference_accel_timing", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.accel_timing_index


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--points", type=int, default=700, help="arc points of the lattice")
    parser.add_argument("--top", type=int, default=10, help="top speed in quanta")
    parser.add_argument("--lattices", type=int, default=20)
    parser.add_argument("--reference", help="a file holding another accel_timing_index")
    args = parser.parse_args()
    cases = lattices(args.lattices, args.points, args.top)
    versions = {"current": accel_timing_index}
    if args.reference:
        versions["reference"] = load_reference(args.reference)
    ms = {name: [] for name in versions}
    for _ in range(2):  # alternating rounds, so neither version has the quieter moment
        for name, fn in versions.items():

            def run(fn=fn):
                for lag, cap in cases:
                    fn(lag, cap, stop_at_goal=True)

            ms[name].append(1000 * best_seconds(run, 1) / len(cases))
    row = {"cpu": cpu_name(), "points": args.points, "top": args.top}
    row |= {f"{name}_ms": round(min(times), 2) for name, times in ms.items()}
    if args.reference:
        reference = versions["reference"]
        same = all(
            _same(
                accel_timing_index(lag, cap, stop_at_goal=stop),
                reference(lag, cap, stop_at_goal=stop),
            )
            for lag, cap in cases
            for stop in (True, False)
        )
        row |= {"same_indices": same, "speedup": round(row["reference_ms"] / row["current_ms"], 2)}
    for name, times in ms.items():
        print(f"{name}: {min(times):.2f} ms a call (rounds {', '.join(f'{t:.2f}' for t in times)})")
    print(json.dumps(row))


if __name__ == "__main__":
    main()
