"""Stage 1 and 2: the single-agent PPO policy in the maze and its trajectory dataset."""

from typing import ClassVar

import dagster as dg
import numpy as np
from pydantic import Field

from mrdiff.maze import load_maze
from mrdiff.plots.charts import plot_curve, plot_histogram
from mrdiff.plots.maps import plot_coverage
from mrdiff.rl.maze_policy import MazePolicyConfig, config_from_dict, train_maze_policy
from mrdiff.rl.trajectories import (
    TrajectoryConfig,
    arrival_steps,
    collect_trajectories,
    trajectory_problems,
)
from pipeline.defaults import library_config
from pipeline.edge import EdgeConfig, maze_file_digest
from pipeline.stage import StageResult, config_dict, materialize
from pipeline.storage import load_upstream
from pipeline.tracking import MlflowTracking

GROUP = "single_agent"


class PolicyConfig(
    library_config(MazePolicyConfig, exclude=["ppo.torch_threads"], base=EdgeConfig)
):
    """single_agent_policy: PPO in the maze; every field and default is MazePolicyConfig's
    (`env`: the task and its maze, `ppo`: PPO's settings)."""

    OP: ClassVar[str] = "single_agent_policy"


@dg.asset(
    code_version="2",
    owners=["team:mrdiff"],
    group_name=GROUP,
    kinds={"pytorch", "mlflow"},
    description="PPO policy of one car in the maze (state dict + config), with its held-out "
    "success rate and the rolling success curve (window 50 episodes).",
)
def single_agent_policy(
    context: dg.AssetExecutionContext, config: PolicyConfig, mlflow: MlflowTracking
) -> dg.Output:
    maze = config.checked_maze("env.maze")  # an unknown name or a missing file fails here
    library_config = config.library(config.to_library)
    # An edited maze file retrains: its geometry is part of the cache key.
    params = {**config_dict(library_config), **maze_file_digest("maze", config.env.maze, maze)}

    def compute(log):
        stored = train_maze_policy(library_config, log)
        curve = stored["curve"]
        figure = plot_curve(
            curve["step"],
            curve["rolling_success"],
            ylim=(0, 1.02),
            ylabel="success rate",
            title="rolling success rate (window 50 episodes)",
        )
        return StageResult(
            value=stored,
            metadata={
                "held_out_success": stored["held_out_success"],
                "held_out_mean_length": stored["held_out_mean_length"],
                "final_rolling_success": curve["rolling_success"][-1],
                "train_seconds": stored["wall_seconds"],
                "env_steps": curve["step"][-1],
            },
            figures={"rolling_success": figure},
        )

    return materialize(context, mlflow, config=params, compute=compute)


class TrajectoriesConfig(library_config(TrajectoryConfig, base=EdgeConfig)):
    """trajectories: rollouts of the policy; every field and default is TrajectoryConfig's."""

    OP: ClassVar[str] = "trajectories"


@dg.asset(
    code_version="3",
    owners=["team:mrdiff"],
    group_name=GROUP,
    kinds={"parquet", "mlflow"},
    deps=[single_agent_policy],
    description="Trajectories of the policy: long-format parquet, one row per trajectory "
    "and timestep (docs/architecture.md, 'Contract: trajectories'), H rows each, each "
    "time-scaled to span the horizon: the start at t = 0, exactly the goal at t = H-1, "
    "moving throughout.",
)
def trajectories(
    context: dg.AssetExecutionContext, config: TrajectoriesConfig, mlflow: MlflowTracking
) -> dg.Output:
    library_config = config.library(config.to_library)

    def compute(log):
        policy = load_upstream(context, "single_agent_policy")
        table, stats = collect_trajectories(policy, library_config, log)
        maze = load_maze(config_from_dict(policy["config"]).env.maze)
        routes, speeds = stats.pop("route_lengths"), stats.pop("mean_speeds")
        paths, arrivals = stats.pop("path_lengths"), stats.pop("rollout_arrivals")
        stored_arrival = arrival_steps(table)
        return StageResult(
            value=table,
            metadata={
                **stats,
                "rows": len(table),
                "horizon": library_config.horizon,
                "arrival_step_min": int(stored_arrival.min()),
                "arrival_step_max": int(stored_arrival.max()),
                "rollout_arrival_step_median": float(np.median(arrivals)),
                "route_length_m_median": float(np.median(routes)),
                "route_length_m_max": float(np.max(routes)),
                "path_length_m_median": float(np.median(paths)),
                "mean_speed_m_s_median": float(np.median(speeds)),
                "mean_speed_m_s_max": float(np.max(speeds)),
            },
            figures={
                "coverage": plot_coverage(maze, table.x.to_numpy(), table.y.to_numpy()),
                "route_lengths": plot_histogram(
                    routes, title="geodesic route length of the kept episodes", xlabel="m"
                ),
                "speeds": plot_histogram(
                    speeds,
                    title="mean speed over the horizon (every trajectory spans it)",
                    xlabel="m/s",
                ),
                "arrival_steps": plot_histogram(
                    np.r_[arrivals, stored_arrival],
                    title=f"arrival step: the policy's (left), stored (all {stored_arrival[0]})",
                    xlabel="step",
                ),
            },
        )

    return materialize(context, mlflow, config=library_config, compute=compute)


class PolicyCheckConfig(EdgeConfig):
    OP: ClassVar[str] = "single_agent_policy_held_out_success"
    min_success: float = Field(
        0.9, ge=0, le=1, description="Held-out success rate the policy must reach."
    )


@dg.asset_check(asset=single_agent_policy, blocking=True, name="held_out_success")
def policy_held_out_success(
    config: PolicyCheckConfig, single_agent_policy: dict
) -> dg.AssetCheckResult:
    """The policy reaches the goal on at least min_success of the held-out pairs."""
    success = float(single_agent_policy["held_out_success"])
    return dg.AssetCheckResult(
        passed=success >= config.min_success,
        metadata={"held_out_success": success, "min_success": config.min_success},
    )


@dg.asset_check(
    asset=trajectories,
    blocking=True,
    name="valid_trajectories",
    additional_ins={"policy": dg.AssetIn("single_agent_policy")},
)
def trajectories_valid(trajectories, policy: dict) -> dg.AssetCheckResult:
    """Schema, H rows each, no NaN, inside the arena, no state in a wall; every trajectory
    starts on its start, ends exactly on its goal with no held tail, and drives no step over
    the car's top speed times the control period."""
    env = config_from_dict(policy["config"]).env
    horizon = int(trajectories.t.max()) + 1
    max_step = TrajectoryConfig().max_step
    problems = trajectory_problems(trajectories, env.maze, horizon=horizon, max_step=max_step)
    return dg.AssetCheckResult(
        passed=not problems,
        metadata={
            "problems": "\n".join(problems) or "none",
            "horizon": horizon,
            "trajectories": int(trajectories.traj_id.nunique()),
        },
    )
