"""Where the guide acts and what it costs: the measurements behind the clean-space guide.

On the latest diffusion_checkpoint and mappo_critic of the mrdiff home (run `make run`):
1. the schedule: at step t, Sigma_t (what scales the noisy guide's term) beside the
   posterior's tau_0 coefficient (what scales the clean guide's shift);
2. one clean-space guided_clearance plan of the validation scenario traced step by step:
   the share of robots with a state inside a wall in the predicted clean plan before and
   after the guide's shift, for each --ascent-steps (one step overshoots into walls the
   wall term cannot see);
3. the wall time of one 4-robot plan (one repeat, 256 DDPM steps) per method with the
   profile's guidance, the median of --timing-runs, torch on --threads threads.
Prints tables and, last, one JSON line.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python -m benchmarks.studies.guidance_anatomy
     [--scenario convoy] [--ascent-steps 1 4] [--timing-runs 3] [--window 1]
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from benchmarks.common import argument_parser, latest_models, median_seconds
from mrdiff.guidance import JointGuide
from mrdiff.maze import load_maze
from mrdiff.planning.methods import METHODS, PlanningConfig
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario

TRACED = (224, 160, 96, 64, 32, 8, 3, 1, 0)


def schedule_rows(model) -> list[dict]:
    schedule = model.schedule
    return [
        {
            "t": t,
            "sigma_t": float(schedule.posterior_variance[t]),
            "x0_coefficient": float(schedule.coef_x0[t]),
        }
        for t in (255, 128, 64, 25, 10, 5, 1, 0)
    ]


class TracingGuide:
    """Wraps a clean-space JointGuide; records the in-wall share before and after its shift."""

    def __init__(self, guide: JointGuide, maze, model):
        self.guide, self.maze, self.model, self.space = guide, maze, model, guide.space
        self.rows: list[dict] = []

    def __call__(self, x, t):
        shift = self.guide(x, t)
        if t in TRACED:
            before = self.maze.sdf(self.model.states(x)[..., :2].detach().numpy())
            after = self.maze.sdf(self.model.states(x + shift)[..., :2].detach().numpy())
            self.rows.append(
                {
                    "t": t,
                    "in_wall_before": float((before < 0).any(axis=1).mean()),
                    "in_wall_after": float((after < 0).any(axis=1).mean()),
                }
            )
        return shift


def trace(model, critic, scenario, maze, planning: PlanningConfig, steps: int) -> list[dict]:
    clearance = planning.guide_config("guided_clearance")
    guidance = dataclasses.replace(clearance, ascent_steps=steps)
    guide = JointGuide(
        model,
        guidance,
        n_robots=scenario.n_robots,
        critic=critic,
        target=torch.tensor(scenario.goal),
        offsets=torch.tensor(scenario.offsets),
        maze=maze,
    )
    tracer = TracingGuide(guide, maze, model)
    repeats = planning.repeats
    starts = torch.as_tensor(np.tile(scenario.starts(), (repeats, 1)), dtype=torch.float32)
    goals = torch.as_tensor(np.tile(scenario.goals(), (repeats, 1)), dtype=torch.float32)
    model.sample(starts, goals, seed=planning.seed, guide=tracer)
    return tracer.rows


def plan_seconds(model, critic, scenario, planning: PlanningConfig, runs: int) -> dict:
    out = {}
    for method in METHODS:
        one = dataclasses.replace(planning, methods=(method,), repeats=1)
        out[method] = median_seconds(
            lambda one=one: plan_scenario(model, critic, scenario, one), runs
        )
    return out


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--scenario", default="convoy", help="traced (a validation scenario)")
    parser.add_argument("--timed", default="paper", help="scenario of the plan timing")
    parser.add_argument("--ascent-steps", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--timing-runs", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--window", type=float, help="guidance window (default: the profile's)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model, critic = latest_models()
    planning = PlanningConfig(seed=1, torch_threads=args.threads)
    if args.window is not None:
        window = dataclasses.replace(planning.guidance, window=args.window)
        planning = dataclasses.replace(planning, guidance=window)

    schedule = schedule_rows(model)
    print("   t   Sigma_t    tau_0 coefficient   ratio")
    for row in schedule:
        ratio = row["x0_coefficient"] / row["sigma_t"] if row["sigma_t"] else float("inf")
        print(f"{row['t']:4d}  {row['sigma_t']:.2e}   {row['x0_coefficient']:.3f}   {ratio:8.0f}")

    scenario = load_scenario(args.scenario)
    maze = load_maze(scenario.maze)
    traces = {}
    for steps in args.ascent_steps:
        traces[steps] = trace(model, critic, scenario, maze, planning, steps)
        print(f"\n{args.scenario}, ascent_steps {steps}: robots with a state in a wall, %")
        print("   t   before the shift   after")
        for row in traces[steps]:
            print(
                f"{row['t']:4d}   {100 * row['in_wall_before']:6.1f}   "
                f"{100 * row['in_wall_after']:6.1f}"
            )

    seconds = plan_seconds(model, critic, load_scenario(args.timed), planning, args.timing_runs)
    print(f"\none 4-robot plan of {args.timed!r}, {args.threads} torch threads (median s):")
    for method, value in seconds.items():
        print(f"  {method:<17} {value:5.2f}")
    print(
        json.dumps(
            {
                "schedule": schedule,
                "traces": {str(k): v for k, v in traces.items()},
                "plan_seconds": seconds,
                "guidance": dataclasses.asdict(planning.guidance),
                "clearance_scale": planning.clearance_scale,
            }
        )
    )


if __name__ == "__main__":
    main()
