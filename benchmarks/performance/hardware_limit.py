"""How far diffusion training, planning and the formation env are from this CPU's limit.

From code with the paper profile (configs/paper.yaml), no checkpoint: the sustained GFLOP/s of
torch conv1d and mm at the U-Net's shapes (--threads threads); the U-Net's and the set critic's
FLOPs, counted with torch.utils.flop_counter (matmuls and convs only); from them the lower
bounds of a training epoch and of 4- and 16-robot plans (guided: plus the critic's value and
gradient on the guided steps; also guided on 32 strided steps, `sampling_steps`); the
achieved times (the epoch extrapolated from --train-batches real training steps on random
data, one plan each with untrained weights) and their ratios to the bound; MuJoCo's raw
mj_step and batched physics against FormationVecEnv.step in agent-steps/s. The last line
printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.hardware_limit [--threads 2]  (--quick: a smoke run)
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import time

import mujoco
import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from benchmarks.common import argument_parser, diffusion_profile
from mrdiff.critics.joint import trajectory_value
from mrdiff.critics.team import SetCritic
from mrdiff.diffusion.model import DiffusionConfig, TrajectoryDiffusion
from mrdiff.diffusion.training import train_step
from mrdiff.envs.formation import FormationVecEnv
from mrdiff.guidance import GuidanceConfig, JointGuide
from mrdiff.numerics import flush_subnormals

TEAMS = (4, 16)
FAST_STEPS = 32  # sampling_steps of the strided sampler timed beside the full one


def counted(fn) -> int:
    with FlopCounterMode(display=False) as counter:
        fn()
    return counter.get_total_flops()


def gflops(fn, seconds: float, rounds: int) -> float:
    """Sustained GFLOP/s of fn: its counted FLOPs times calls over a window of `seconds`."""
    flops = counted(fn)
    for _ in range(3):
        fn()
    best = 0.0
    for _ in range(rounds):
        calls, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < seconds:
            for _ in range(10):
                fn()
            calls += 10
        best = max(best, flops * calls / elapsed / 1e9)
    return best


def shapes(config: DiffusionConfig, length: int) -> dict:
    """conv1d at the U-Net's channel counts and lengths (the training batch; the plans' rows at
    the top level) and mm at two of their im2col GEMMs and at the embedding's Linear."""
    w0, k, b = config.dim, config.kernel, config.batch_size
    top, deep = w0 * config.dim_mults[-1], length // 2 ** (len(config.dim_mults) - 1)
    convs = [(b, w0 * m, w0 * m, length // 2**i) for i, m in enumerate(config.dim_mults)]
    convs += [(b, 2 * top, top, deep)] + [(rows, w0, w0, length) for rows in TEAMS]
    out = {}
    for rows, c_in, c_out, n in convs:
        x, w = torch.randn(rows, c_in, n), torch.randn(c_out, c_in, k)
        conv = lambda x=x, w=w: F.conv1d(x, w, padding=k // 2)  # noqa: E731
        out[f"conv1d b{rows} {c_in}->{c_out} L{n}"] = conv
    gemms = [(b * length, w0 * k, w0), (b * deep, 2 * top * k, top), (b, 4 * w0, 4 * w0)]
    for m, inner, n in gemms:
        a, w = torch.randn(m, inner), torch.randn(inner, n)
        out[f"mm {m}x{inner} @ {inner}x{n}"] = lambda a=a, w=w: a @ w
    return out


def unet_flops(model: TrajectoryDiffusion, batch: int, backward: bool) -> int:
    x = torch.rand(batch, model.length, model.state_dim) * 2 - 1
    cond = torch.rand(batch, 4) * 2 - 1
    if backward:
        return counted(lambda: model.loss(x, cond).backward())
    t = torch.zeros(batch, dtype=torch.long)
    with torch.no_grad():
        return counted(lambda: model.model(x, t, cond))


def critic_flops(model: TrajectoryDiffusion, critic: SetCritic, n: int) -> int:
    """V(X) of one N-robot plan and its gradient, through the spline as the guide takes it."""
    x = torch.randn(n, model.length, model.state_dim, requires_grad=True)
    target, offsets = torch.zeros(2), torch.randn(n, 2)

    def run() -> None:
        positions = model.states(x)[..., :2][None]  # [1, N, H, 2]
        torch.autograd.grad(trajectory_value(critic, positions, target, offsets).sum(), x)

    return counted(run)


def epoch_time(model: TrajectoryDiffusion, n_traj: int, batches: int) -> tuple[float, float]:
    """Seconds per training step (`train_step`, the step train_diffusion takes, EMA included)
    and per epoch."""
    cfg = model.config
    optimizer = torch.optim.Adam(model.model.parameters(), lr=cfg.learning_rate, fused=True)
    ema = copy.deepcopy(model.model).requires_grad_(False)
    x0 = torch.rand(cfg.batch_size, model.length, model.state_dim) * 2 - 1
    cond = torch.rand(cfg.batch_size, 4) * 2 - 1
    for step in range(batches + 2):
        if step == 2:  # the first steps pay one-off allocations
            start = time.perf_counter()
        train_step(model, ema, optimizer, x0, cond)
    per_step = (time.perf_counter() - start) / batches
    return per_step, per_step * -(-n_traj // cfg.batch_size)


def plan_time(
    model: TrajectoryDiffusion, n: int, guidance: GuidanceConfig | None, rng, steps=None
) -> float:
    """Seconds of one plan of n robots between random starts and goals in [-10, 10]^2, on
    `steps` sampling steps (None: all); the sampler's network is built before the clock."""
    starts, goals = (torch.tensor(rng.uniform(-10, 10, (n, 2)), dtype=torch.float32) for _ in "sg")
    target, guide = goals.mean(0), None
    if guidance is not None:
        critic = SetCritic()  # default sizes, untrained: the cost does not depend on its weights
        guide = JointGuide(
            model, guidance, n_robots=n, critic=critic, target=target, offsets=goals - target
        )
    flush_subnormals()  # as guided_plans samples
    model.sample(starts, goals, seed=0, steps=1)  # warm-up; the first one traces the network
    start = time.perf_counter()
    model.sample(starts, goals, seed=0, guide=guide, steps=steps)
    return time.perf_counter() - start


def physics_rates(steps: int, num_envs: int, seed: int) -> dict:
    """Agent-steps/s (one car for one control period) of FormationVecEnv.step, of raw batched
    physics on its worlds, and of mj_step on a copy of its first world (one thread); each runs
    num_envs * steps control periods."""
    env = FormationVecEnv(num_envs)
    sim, n_cars, substeps = env.sim, env.n_agents, env.sim.sim.substeps
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, num_envs, n_cars, 2))

    def timed(step, calls: int) -> float:
        start = time.perf_counter()
        for i in range(calls):
            step(i)
        return calls / (time.perf_counter() - start)

    env.reset(seed=seed)
    env.step(actions[0])  # writes ctrl, which the raw loops keep
    data = mujoco.MjData(sim.model)
    data.qpos[:], data.qvel[:], data.ctrl[:] = sim.qpos[0], sim.qvel[0], sim.ctrl[0]
    mj = timed(lambda i: mujoco.mj_step(sim.model, data), num_envs * steps * substeps)
    raw = timed(lambda i: sim.batch.step(nstep=substeps), steps)
    env.reset(seed=seed)
    stepped = timed(lambda i: env.step(actions[i]), steps)
    return {
        "substeps": substeps,
        "nthread": sim.batch.nthread,
        "mj_step_physics_steps_per_s": mj,
        "mj_step_agent_steps_per_s": mj / substeps * n_cars,
        "batch_agent_steps_per_s": raw * num_envs * n_cars,
        "env_agent_steps_per_s": stepped * num_envs * n_cars,
    }


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--seconds", type=float, default=0.5, help="window per GEMM shape")
    parser.add_argument("--rounds", type=int, default=3, help="windows per GEMM shape")
    parser.add_argument("--train-batches", type=int, default=20)
    parser.add_argument("--ascent-steps", type=int, default=GuidanceConfig().ascent_steps)
    parser.add_argument("--env-steps", type=int, default=200, help="control periods timed")
    parser.add_argument("--num-envs", type=int, default=64, help="worlds of the MuJoCo runs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="tiny repetitions, 16 denoising steps")
    args = parser.parse_args()
    config, horizon, n_traj = diffusion_profile()
    if args.quick:
        args.seconds, args.rounds, args.train_batches, args.env_steps = 0.05, 1, 3, 10
        config = dataclasses.replace(config, n_steps=16)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    load, wall, cpu = os.getloadavg()[0], time.perf_counter(), time.process_time()
    # The normaliser's range only scales inputs; the arena is [-10, 10]^2 plus margin.
    model = TrajectoryDiffusion(config, horizon, torch.full((2,), -12.0), torch.full((2,), 12.0))
    guidance = GuidanceConfig(ascent_steps=args.ascent_steps)  # the paper profile's otherwise
    steps, guided_steps = config.n_steps, round(guidance.window * config.n_steps)
    fast = min(FAST_STEPS, steps)  # the strided sampler's steps, of which these are guided
    fast_guided = int((model.sampling_times(fast) < guided_steps).sum())

    with torch.no_grad():
        calls = shapes(config, model.length)
        rates = {name: gflops(fn, args.seconds, args.rounds) for name, fn in calls.items()}
    best = max(rates.values())
    cpus = os.cpu_count()
    print(f"torch {torch.__version__}, {args.threads} threads, {cpus} CPUs, load {load:.2f}")
    print(f"sustained GFLOP/s ({args.seconds} s windows, best of {args.rounds}):")
    for name, r in {**rates, "best (used for the bounds)": best}.items():
        print(f"  {name:<30}{r:>8.1f}")

    b = config.batch_size
    forward = unet_flops(model, b, backward=False) / b
    train = unet_flops(model, b, backward=True) / b
    params = sum(p.numel() for p in model.model.parameters())
    print(
        f"U-Net dim {config.dim}, mults {config.dim_mults}, {model.length} control points, "
        f"{params:,} params; MFLOP a sample (matmuls and convs only): forward "
        f"{forward / 1e6:.2f}, forward + backward {train / 1e6:.2f}"
    )
    work, per_ascent = {"epoch": n_traj * train}, {}
    for n in TEAMS:
        work[f"plan{n}"] = steps * unet_flops(model, n, backward=False)
        per_ascent[n] = critic_flops(model, SetCritic(), n)
        work[f"guided{n}"] = work[f"plan{n}"] + guided_steps * args.ascent_steps * per_ascent[n]
        work[f"fast{n}"] = work[f"plan{n}"] * fast / steps
        work[f"fast{n}"] += fast_guided * args.ascent_steps * per_ascent[n]
    print(
        f"SetCritic value + gradient over {horizon} states, MFLOP: "
        + ", ".join(f"{per_ascent[n] / 1e6:.2f} at {n} robots" for n in TEAMS)
        + f"; x {args.ascent_steps} ascent steps x {guided_steps} guided steps a plan"
    )

    per_step, epoch = epoch_time(model, n_traj, args.train_batches)
    achieved = {"epoch": epoch}
    for n in TEAMS:
        achieved[f"plan{n}"] = plan_time(model, n, None, rng)
        achieved[f"guided{n}"] = plan_time(model, n, guidance, rng)
        achieved[f"fast{n}"] = plan_time(model, n, guidance, rng, fast)
    labels = {
        "epoch": f"training epoch ({n_traj} trajectories, batch {b})",
        **{f"plan{n}": f"{n}-robot plan, unguided, {steps} steps" for n in TEAMS},
        **{f"guided{n}": f"{n}-robot plan, guided (untrained critic)" for n in TEAMS},
        **{f"fast{n}": f"{n}-robot plan, guided, {fast} steps" for n in TEAMS},
    }
    bound = {key: work[key] / (best * 1e9) for key in labels}
    ratio = {key: achieved[key] / bound[key] for key in labels}
    print(f"\n{'':<44}{'GFLOP':>9}{'bound s':>10}{'achieved s':>12}{'ratio':>8}")
    for key, label in labels.items():
        figures = f"{work[key] / 1e9:>9.2f}{bound[key]:>10.4f}{achieved[key]:>12.3f}"
        print(f"{label:<44}{figures}{ratio[key]:>7.0f}x")
    print(
        f"(epoch: {args.train_batches} timed training steps of {per_step * 1000:.1f} ms, "
        f"extrapolated to {-(-n_traj // b)} batches; plans: one each, untrained weights)"
    )

    sim = physics_rates(args.env_steps, args.num_envs, args.seed)
    env = sim["env_agent_steps_per_s"]
    print(f"\nMuJoCo, 4 cars a world; an agent-step is one car for {sim['substeps']} physics steps")
    print(f"{'':<44}{'agent-steps/s':>14}{'env / this':>12}")
    rows = (
        ("mj_step, 1 world, 1 thread", "mj_step"),
        (f"raw batch.step, {args.num_envs} worlds, nthread {sim['nthread']}", "batch"),
        (f"FormationVecEnv.step, {args.num_envs} envs", "env"),
    )
    for label, key in rows:
        rate = sim[f"{key}_agent_steps_per_s"]
        print(f"{label:<44}{rate:>14,.0f}{env / rate:>12.2f}")
    print(f"(mj_step: {sim['mj_step_physics_steps_per_s']:,.0f} physics steps/s of one world)")

    # Below the thread count: other processes took CPU time this run needed.
    share = (time.process_time() - cpu) / (time.perf_counter() - wall)
    print(f"CPU time / wall time of this run: {share:.2f} ({cpus} CPUs)")
    tables = {"flops": work, "bound_s": bound, "achieved_s": achieved, "ratio": ratio}
    result = {f"{k}_{what}": v[k] for what, v in tables.items() for k in labels}
    result.update(threads=args.threads, load=load, cpu_share=share, n_steps=steps, gflops=rates)
    result.update(best_gflops=best, unet_forward_flops=forward, unet_train_flops=train)
    result.update(train_step_s=per_step)
    print(json.dumps({**result, **sim}))


if __name__ == "__main__":
    main()
