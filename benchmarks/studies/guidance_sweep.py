"""Choose the guidance settings on the validation scenario (`ring`), never on `paper`.

Loads the latest diffusion_checkpoint and mappo_critic from the mrdiff home (materialise
them first, e.g. `make run`), plans the scenario with baseline and guided for every lambda
(x window x clip x space) of the grid from the same noise, and records one MLflow run per setting
in experiment `mrdiff-guidance-sweep` (params: the settings; metrics: means and stds of
R_agent, R_obs, goal error, path length, plan seconds, and deltas to the baseline). Prints a
table and, last, one JSON line.

Run: MRDIFF_HOME=.mrdiff .venv/bin/python -m benchmarks.studies.guidance_sweep
     [--scenario ring] [--scales 0.5 1 2 4 8] [--windows 1.0 0.5] [--clearance 0 1]
     [--spaces noisy clean] [--ascent-steps 1 4] [--max-gradients 0 0.1]
"""

from __future__ import annotations

import itertools
import json

import mlflow

from benchmarks.common import argument_parser, latest_models, refuse_test_scenarios
from mrdiff.evaluation.plans import evaluate_plans, summarise
from mrdiff.guidance import GuidanceConfig
from mrdiff.maze import load_maze
from mrdiff.planning.methods import PlanningConfig
from mrdiff.planning.planner import plan_scenario
from mrdiff.scenarios.scenario import load_scenario
from pipeline import home


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--scenario", default="ring")
    parser.add_argument("--scales", type=float, nargs="+", default=[0.5, 1.0, 2.0, 4.0, 8.0])
    parser.add_argument("--windows", type=float, nargs="+", default=[1.0])
    parser.add_argument("--max-gradients", type=float, nargs="+", default=[0.0])
    parser.add_argument("--clearance", type=float, nargs="+", default=[0.0])
    parser.add_argument("--spaces", nargs="+", default=["noisy"], choices=["noisy", "clean"])
    parser.add_argument("--ascent-steps", type=int, nargs="+", default=[1])
    parser.add_argument("--threads", type=int, default=2, help="torch threads of the planner")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    refuse_test_scenarios(parser, [args.scenario], "choose guidance")
    model, critic = latest_models()
    scenario = load_scenario(args.scenario)
    maze = load_maze(scenario.maze)
    mlflow.set_tracking_uri(home.mlflow_tracking_uri())
    mlflow.set_experiment("mrdiff-guidance-sweep")

    baseline = evaluate_plans(
        plan_scenario(
            model,
            critic,
            scenario,
            PlanningConfig(
                methods=("baseline",),
                repeats=args.repeats,
                seed=args.seed,
                torch_threads=args.threads,
            ),
        )
    )
    base = summarise(baseline).iloc[0]
    rows = [{"setting": "baseline", **_means(base)}]
    grid = itertools.product(
        args.spaces,
        args.ascent_steps,
        args.scales,
        args.windows,
        args.max_gradients,
        args.clearance,
    )
    for space, steps, scale, window, clip, clearance in grid:
        if steps > 1 and space != "clean":
            continue  # ascent steps exist in the clean space only
        guidance = GuidanceConfig(
            scale=scale,
            window=window,
            max_gradient=clip or None,
            space=space,
            ascent_steps=steps,
            clearance_scale=clearance,
        )
        method = "guided_clearance" if clearance else "guided"
        config = PlanningConfig(
            methods=(method,),
            repeats=args.repeats,
            guidance=guidance,
            seed=args.seed,
            torch_threads=args.threads,
        )
        params = {
            "space": space,
            "ascent_steps": steps,
            "scale": scale,
            "window": window,
            "max_gradient": clip,
            "clearance": clearance,
        }
        try:
            plans = plan_scenario(model, critic, scenario, config, maze)
        except ValueError as exc:  # a diverging setting is a result of the sweep, not a crash
            print(f"{json.dumps(params)}: {exc}")
            continue
        summary = summarise(evaluate_plans(plans)).iloc[0]
        means = _means(summary)
        means["r_agent_delta"] = means["r_agent_mean"] - base["r_agent_mean"]
        means["r_obs_delta"] = means["r_obs_mean"] - base["r_obs_mean"]
        name = f"{args.scenario} {space} lambda={scale} window={window}"
        with mlflow.start_run(run_name=name):
            mlflow.log_params({**params, "scenario": args.scenario, "repeats": args.repeats})
            mlflow.log_metrics(means)
        rows.append({"setting": json.dumps(params), **means})
    print(f"{'setting':<70} R_agent  delta   R_obs  delta   goal_m  path_m  in wall %")
    for row in rows:
        print(
            f"{row['setting']:<70} {row['r_agent_mean']:6.1f} {row.get('r_agent_delta', 0):+6.1f}"
            f"  {row['r_obs_mean']:6.1f} {row.get('r_obs_delta', 0):+6.1f}"
            f"  {row['goal_error_m_mean']:.1e} {row['path_length_m_mean']:6.1f}"
            f"  {row['in_wall_pct_mean']:5.1f}"
        )
    print(json.dumps({"scenario": args.scenario, "repeats": args.repeats, "rows": rows}))


def _means(summary) -> dict[str, float]:
    keys = ("r_agent", "r_obs", "goal_error_m", "min_separation_m", "path_length_m", "in_wall_pct")
    out = {f"{k}_mean": float(summary[f"{k}_mean"]) for k in keys}
    out |= {f"{k}_std": float(summary[f"{k}_std"]) for k in ("r_agent", "r_obs")}
    out["plan_seconds_mean"] = float(summary["plan_seconds_mean"])
    return out


if __name__ == "__main__":
    main()
