"""Stage 7: the MAPPO critic of the open-space formation task (the coordination value)."""

from typing import ClassVar

import dagster as dg
import numpy as np
from pydantic import Field

from mrdiff.critics.joint import (
    critic_from_state,
    overlap_preference,
    separation_rates,
    value_field,
)
from mrdiff.plots.charts import plot_robot_curves
from mrdiff.plots.maps import plot_value_field
from mrdiff.rl.mappo import MappoConfig, train_mappo
from pipeline.defaults import library_config
from pipeline.edge import EdgeConfig
from pipeline.stage import StageResult, materialize
from pipeline.tracking import MlflowTracking

GROUP = "coordination"


class MappoCriticConfig(
    library_config(MappoConfig, exclude=["ppo.torch_threads", "env.neighbours"], base=EdgeConfig)
):
    """mappo_critic: MAPPO in open space, 4 robots (joint critic) or teams of every size in
    team_sizes (set critic); every field and default is MappoConfig's (`env`: the formation
    task, `ppo`: PPO's settings; the set critic's width of view is `neighbours`)."""

    OP: ClassVar[str] = "mappo_critic"


def _gradient_figure(stored: dict):
    """grad V over robot 0's position, the others at rest in their places, target 10 m NE."""
    critic = critic_from_state(stored)
    offsets = np.asarray(stored["offsets"])
    target = np.array([10.0, 10.0]) / np.sqrt(2)
    # The group's centroid at the origin, so the grid shows every robot.
    field = value_field(critic, offsets, 0, target, offsets, centre=(0.0, 0.0), cells=25)
    return plot_value_field(
        field["x"],
        field["y"],
        field["value"],
        field["grad"],
        offsets[1:],
        slots=offsets[0],
        title="V and grad V over robot 0's position (others fixed, target 10 m NE)",
    )


@dg.asset(
    code_version="2",  # 2: the set critic of any team size
    owners=["team:mrdiff"],
    group_name=GROUP,
    kinds={"pytorch", "mlflow"},
    description="MAPPO's centralised critic V(s) of robots in formation in open space, joint "
    "(4 robots) or set (any team size), with the actor, config and formation-distance curve.",
)
def mappo_critic(
    context: dg.AssetExecutionContext, config: MappoCriticConfig, mlflow: MlflowTracking
) -> dg.Output:
    library_config = config.library(config.to_library)

    def compute(log):
        stored = train_mappo(library_config, log)
        curves, evaluation = stored["curves"], stored["evaluation"]
        critic, offsets = critic_from_state(stored), np.asarray(stored["offsets"])
        # The critic's coordination sense on 1,000 synthetic states each (mrdiff/critics/joint.py).
        preference = overlap_preference(critic, offsets)
        separation = separation_rates(critic, offsets, gap=0.3)
        (trace,) = evaluation["trace"][:1]
        by_size = curves.get("labels") is not None  # the set critic: one line per team size
        figures = {
            "formation_distance": plot_robot_curves(
                curves["step"],
                curves["formation_distance"],
                title="formation error at episode end, per team size (last 50 episodes each)"
                if by_size
                else "distance to formation target at episode end (last 50 episodes)",
                ylabel="m",
                labels=curves.get("labels"),
            ),
            "formation_episode": plot_robot_curves(
                np.arange(1, len(trace) + 1),
                trace,
                title="distance to formation target, one evaluation episode",
                ylabel="m",
                xlabel="step (0.14 s)",
            ),
            "value_gradient": _gradient_figure(stored),
        }
        return StageResult(
            value=stored,
            metadata={
                "eval_formation_error_m": evaluation["formation_error"],
                "eval_formation_error_median_m": evaluation["formation_error_median"],
                "eval_success_rate": evaluation["success_rate"],
                "eval_goal_distance_m": evaluation["goal_distance"],
                "eval_mean_length": evaluation["mean_length"],
                "overlap_preference": preference,
                "grad_separating_share": separation["separating"],
                "grad_in_place_robot_away_share": separation["robot_in_place"],
                "grad_drifted_robot_away_share": separation["drifted_robot"],
                "final_rolling_success": curves["rolling_success"][-1],
                "train_seconds": stored["wall_seconds"],
                "env_steps": stored["global_step"],
                "critic": library_config.critic,
                **{
                    f"eval_formation_error_n{n}_m": result["formation_error"]
                    for n, result in stored.get("evaluation_by_size", {}).items()
                },
                **{
                    f"eval_success_rate_n{n}": result["success_rate"]
                    for n, result in stored.get("evaluation_by_size", {}).items()
                },
            },
            figures=figures,
        )

    return materialize(context, mlflow, config=library_config, compute=compute)


class MappoCheckConfig(EdgeConfig):
    OP: ClassVar[str] = "mappo_critic_formation_error"
    max_formation_error: float = Field(
        1.0, ge=0, description="Largest mean final formation error (m) on the evaluation episodes."
    )
    max_goal_distance: float = Field(
        3.0,
        ge=0,
        description="Largest mean final distance (m) of a robot to its goal on the evaluation "
        "episodes: a team that holds its formation where it stands passes the formation bound.",
    )


@dg.asset_check(asset=mappo_critic, blocking=True, name="formation_error")
def mappo_formation_error(config: MappoCheckConfig, mappo_critic: dict) -> dg.AssetCheckResult:
    """The trained team ends its evaluation episodes in formation within max_formation_error,
    and at its goal within max_goal_distance."""
    evaluation = mappo_critic["evaluation"]
    error = float(evaluation["formation_error"])
    goal_distance = float(np.mean(evaluation["goal_distance"]))
    return dg.AssetCheckResult(
        passed=error <= config.max_formation_error and goal_distance <= config.max_goal_distance,
        metadata={
            "eval_formation_error_m": error,
            "max_formation_error": config.max_formation_error,
            "eval_goal_distance_m": goal_distance,
            "max_goal_distance": config.max_goal_distance,
            "eval_success_rate": float(evaluation["success_rate"]),
        },
    )
