"""Throughput of the batched envs against the raw batched physics under them.

Four measurements on the same number of worlds (--num-envs), one env-step being one control
period (SimConfig.substeps physics steps of every world):

  1. maze raw:       BatchSim on maze_world(load_maze("paper")), cars reset to free poses with
                     a moderate throttle, timing `sim.batch.step(nstep=substeps)` loops;
  2. MazeNav:        MazeNavVecEnv.step with uniform random actions, autoresets included;
  3. formation raw:  the same on open_world with 4 cars per world;
  4. Formation:      FormationVecEnv.step with uniform random actions (agent-steps = 4x).

The four run in turn for --rounds rounds and each reports its median, so that background load
touches both sides of each ratio alike. The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.env_throughput   (or --quick for a smoke run)
"""

from __future__ import annotations

import json
import os
import statistics
import time
from collections.abc import Callable

import numpy as np

from benchmarks.common import argument_parser
from mrdiff.envs.formation import PAPER_OFFSETS, FormationVecEnv
from mrdiff.envs.maze_nav import MazeNavConfig, MazeNavVecEnv
from mrdiff.maze import load_maze
from mrdiff.sim.batch import BatchSim
from mrdiff.sim.car import SimConfig
from mrdiff.sim.worlds import maze_world, open_world

THROTTLE = 0.5  # raw runs: half the top wheel speed, with a little random steering
TARGET_RATIO, TARGET_RATE = 0.5, 5_000


def timed(step: Callable[[int], object], steps: int, warmup: int) -> float:
    """Seconds taken by step(t) for t in range(steps), after `warmup` untimed calls."""
    for t in range(warmup):
        step(t)
    start = time.perf_counter()
    for t in range(steps):
        step(t)
    return time.perf_counter() - start


def raw_runner(sim: BatchSim, poses: Callable[[], np.ndarray], args) -> Callable[[], float]:
    """A measurement of raw physics: reset to poses(), set a steady ctrl, loop batch.step."""
    rng = np.random.default_rng(args.seed)
    actions = np.stack(
        [
            np.full((sim.n_worlds, sim.n_cars), THROTTLE),
            rng.uniform(-0.3, 0.3, (sim.n_worlds, sim.n_cars)),
        ],
        axis=-1,
    )
    nstep = sim.sim.substeps

    def run() -> float:
        sim.reset(np.arange(sim.n_worlds), poses())
        sim.step(actions)  # writes ctrl, which the raw loop then keeps
        return timed(lambda t: sim.batch.step(nstep=nstep), args.steps, args.warmup)

    return run


def env_runner(env, shape: tuple[int, ...], args) -> Callable[[], float]:
    """A measurement of env.step with uniform random actions of `shape`, drawn before timing."""
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-1, 1, (args.warmup + args.steps, *shape)).astype(np.float32)

    def run() -> float:
        env.reset(seed=args.seed)
        return timed(lambda t: env.step(actions[t]), args.steps, args.warmup)

    return run


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="tiny run: 16 envs, 20 steps")
    args = parser.parse_args()
    if args.quick:
        args.num_envs, args.steps, args.warmup = 16, 20, 5
    n, cfg = args.num_envs, SimConfig()

    maze = load_maze(MazeNavConfig().maze)
    maze_sim = BatchSim(maze_world(maze, 1, cfg), n, 1, cfg)
    pose_rng = np.random.default_rng(args.seed)

    def maze_poses() -> np.ndarray:
        xy = maze.sample_free_points(n, pose_rng, clearance=MazeNavConfig().clearance)
        return np.concatenate([xy, pose_rng.uniform(-np.pi, np.pi, (n, 1))], -1)[:, None]

    offsets = np.asarray(PAPER_OFFSETS)
    formation_sim = BatchSim(open_world(len(offsets), cfg), n, len(offsets), cfg)

    def formation_poses() -> np.ndarray:
        xy = pose_rng.uniform(-5, 5, (n, 1, 2)) + offsets
        return np.concatenate([xy, pose_rng.uniform(-np.pi, np.pi, (n, len(offsets), 1))], -1)

    runners = {
        "maze raw": raw_runner(maze_sim, maze_poses, args),
        "MazeNav": env_runner(MazeNavVecEnv(n), (n, 2), args),
        "formation raw": raw_runner(formation_sim, formation_poses, args),
        "Formation": env_runner(FormationVecEnv(n), (n, len(offsets), 2), args),
    }
    rates: dict[str, list[float]] = {name: [] for name in runners}
    for _ in range(args.rounds):
        for name, run in runners.items():
            rates[name].append(n * args.steps / run())
    rate = {name: statistics.median(r) for name, r in rates.items()}
    maze_ratio = rate["MazeNav"] / rate["maze raw"]
    formation_ratio = rate["Formation"] / rate["formation raw"]
    ratio = {
        "maze raw": 1.0,
        "MazeNav": maze_ratio,
        "formation raw": 1.0,
        "Formation": formation_ratio,
    }

    nthread, cpus = maze_sim.batch.nthread, os.cpu_count()
    print(
        f"num_envs {n}, {args.steps} timed steps (+{args.warmup} warm-up) x {args.rounds} "
        f"rounds, control period {cfg.control_period} s = {cfg.substeps} substeps of "
        f"{cfg.timestep} s, nthread {nthread} of {cpus} CPUs"
    )
    print(f"{'measurement':<15}{'env-steps/s':>13}{'ratio to raw':>14}   per round")
    for name, r in rates.items():
        per_round = " ".join(f"{x:,.0f}" for x in r)
        print(f"{name:<15}{rate[name]:>13,.0f}{ratio[name]:>14.3f}   {per_round}")
    agents = len(offsets) * rate["Formation"]
    print(f"{'  (agents)':<15}{agents:>13,.0f}{'':>14}   agent-steps/s of Formation")
    verdict = {True: "PASS", False: "FAIL"}
    print(f"MazeNav batched >= {TARGET_RATIO} of raw: {verdict[maze_ratio >= TARGET_RATIO]}")
    print(f"MazeNav >= {TARGET_RATE:,} env-steps/s: {verdict[rate['MazeNav'] >= TARGET_RATE]}")
    result = {
        "num_envs": n,
        "steps": args.steps,
        "rounds": args.rounds,
        "substeps": cfg.substeps,
        "control_period": cfg.control_period,
        "maze_raw_steps_per_s": rate["maze raw"],
        "maze_env_steps_per_s": rate["MazeNav"],
        "maze_ratio": maze_ratio,
        "formation_raw_steps_per_s": rate["formation raw"],
        "formation_env_steps_per_s": rate["Formation"],
        "formation_agent_steps_per_s": agents,
        "formation_ratio": formation_ratio,
        "nthread": nthread,
        "cpu_count": cpus,
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
