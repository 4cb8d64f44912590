"""The paper's experiment with wall-safe plans: R_agent and R_obs of `paper`, old and new.

Plans the `paper` scenario's 4 robots, 10 paired repeats (every method of a repeat from the
same initial and step noise), with the home's latest diffusion_checkpoint and mappo_critic:
baseline and guided (the MAPPO value, the paper profile's lambda) as the pipeline plans them,
and each again with the wall cost of `WallSafetyConfig` added to its guide (uncapped, the
last quarter of the steps). Prints R_agent and R_obs (mean over repeats) with the paired
change of the guided drop, and the share of robots' plans that are wall-safe (body, swept).
The last line printed is one JSON object.

Run: MRDIFF_HOME=<home> DAGSTER_HOME=<home>/dagster .venv/bin/python
     -m benchmarks.studies.wall_safety_paper [--repeats 10]
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from benchmarks.common import argument_parser, latest_models
from mrdiff.evaluation.metrics import interference
from mrdiff.evaluation.stats import paired_comparison
from mrdiff.evaluation.validity import plan_validity
from mrdiff.guidance import JointGuide
from mrdiff.guidance.wall_safety import WallSafetyConfig
from mrdiff.maze import load_maze
from mrdiff.planning.methods import PlanningConfig
from mrdiff.scenarios.scenario import load_scenario


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model, critic = latest_models()
    scenario, maze = load_scenario("paper"), load_maze("paper")
    n, r = scenario.n_robots, args.repeats
    starts = torch.as_tensor(np.tile(scenario.starts(), (r, 1)), dtype=torch.float32)
    goals = torch.as_tensor(np.tile(scenario.goals(), (r, 1)), dtype=torch.float32)
    shape = (r * n, 1 + model.config.n_steps, model.length, model.state_dim)
    drawn = torch.randn(shape, generator=torch.Generator().manual_seed(args.seed))
    noise, step_noise = drawn[:, 0], drawn[:, 1:].transpose(0, 1)
    walls = WallSafetyConfig().guidance()
    value = PlanningConfig().guide_config("guided")  # the value term alone
    guides = {
        "baseline": None,
        "baseline + wall cost": walls,
        "guided": value,
        "guided + wall cost": dataclasses.replace(
            value,
            clearance_scale=walls.clearance_scale,
            clearance_cap=walls.clearance_cap,
            clearance_margin=walls.clearance_margin,
        ),
    }
    rows, per_repeat = [], {}
    for name, config in guides.items():
        guide = None
        if config is not None:
            guide = JointGuide(
                model,
                config,
                n_robots=n,
                critic=critic if config.scale > 0 else None,
                target=torch.tensor(scenario.goal),
                offsets=torch.tensor(scenario.offsets),
                maze=maze,
            )
        plans = model.sample(
            starts, goals, initial_noise=noise, step_noise=step_noise, guide=guide
        ).numpy()[..., :2]
        joint = plans.reshape(r, n, *plans.shape[1:])
        metrics = [interference(j, scenario.goals(), maze) for j in joint]
        safe = plan_validity(plans, starts.numpy(), goals.numpy(), maze)["wall_safe"]
        per_repeat[name] = np.array([m["r_agent"] for m in metrics])
        row = {
            "method": name,
            "r_agent": float(np.mean(per_repeat[name])),
            "r_agent_std": float(np.std(per_repeat[name], ddof=1)),
            "r_obs": float(np.mean([m["r_obs"] for m in metrics])),
            "wall_safe_robots": float(safe.mean()),
            "wall_safe_joint": float(safe.reshape(r, n).all(axis=1).mean()),
        }
        rows.append(row)
        print(
            f"{name:>20}: R_agent {row['r_agent']:.1f} +- {row['r_agent_std']:.1f} %, R_obs "
            f"{row['r_obs']:.1f} %, wall-safe robots {100 * row['wall_safe_robots']:.0f} %, "
            f"joint plans with every body clear {100 * row['wall_safe_joint']:.0f} %",
            flush=True,
        )
    for old, new in (("baseline", "guided"), ("baseline + wall cost", "guided + wall cost")):
        drop = paired_comparison(per_repeat[old], per_repeat[new])
        print(f"guided drop, {old} -> {new}: {json.dumps(drop)}")
        rows.append({"drop": f"{old} -> {new}", **drop})
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
