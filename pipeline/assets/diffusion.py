"""Stage 3: the trajectory diffusion model trained on the trajectories asset."""

from typing import ClassVar

import dagster as dg
from pydantic import Field

from mrdiff.diffusion.model import DiffusionConfig, from_checkpoint
from mrdiff.diffusion.training import train_diffusion
from mrdiff.diffusion.unet import check_horizon
from mrdiff.evaluation.metrics import max_plan_step
from mrdiff.guidance.wall_safety import (
    WallSafetyConfig,
    held_out_quality,
    held_out_trips,
    held_out_validity,
)
from mrdiff.plots.charts import plot_curve
from mrdiff.plots.maps import plot_plans
from mrdiff.sim.limits import car_dynamics
from pipeline.assets.single_agent import trajectories
from pipeline.defaults import library_config
from pipeline.edge import EdgeConfig, field_error, maze_file_digest, upstream_metadata
from pipeline.stage import StageResult, materialize
from pipeline.storage import load_upstream
from pipeline.tracking import MlflowTracking


class DiffusionStageConfig(
    library_config(DiffusionConfig, exclude=["torch_threads"], base=EdgeConfig)
):
    """diffusion_checkpoint: the Temporal U-Net DDPM; every field and default but the
    held-out evaluation's is DiffusionConfig's."""

    OP: ClassVar[str] = "diffusion_checkpoint"

    maze: str = Field("paper", description="Maze of the held-out evaluation pairs.")
    eval_pairs: int = Field(
        400, ge=1, description="Held-out start/goal pairs for the quality check."
    )
    eval_seed: int = Field(
        20_261_218,
        ge=0,
        description="Seed of the held-out pairs and their noise; no setting was tuned on it.",
    )


@dg.asset(
    code_version="4",
    owners=["team:mrdiff"],
    group_name="diffusion",
    kinds={"pytorch", "mlflow"},
    deps=[trajectories],
    description="Temporal U-Net DDPM over the trajectories, start and goal inpainted: "
    "weights, config and normaliser, with its plan quality on held-out pairs.",
)
def diffusion_checkpoint(
    context: dg.AssetExecutionContext, config: DiffusionStageConfig, mlflow: MlflowTracking
) -> dg.Output:
    library_config = config.library(config.to_library)
    maze = config.checked_maze("maze")  # the evaluation maze, checked before training
    horizon = upstream_metadata(context, "trajectories", "horizon")
    if library_config.knots:  # the U-Net runs over the control points, not the states
        try:
            check_horizon(library_config.knots, library_config.dim_mults)
        except ValueError as exc:
            raise field_error(config.OP, "knots", library_config.knots, str(exc)) from None
    elif horizon is not None:
        try:
            check_horizon(horizon, library_config.dim_mults)
        except ValueError as exc:
            raise field_error("trajectories", "horizon", horizon, str(exc)) from None

    def compute(log):
        table = load_upstream(context, "trajectories")
        model, info = train_diffusion(table, library_config, log)
        # The maze checked (and digested into the cache key) above, not a second read of
        # its file after minutes of training.
        quality, (plans, starts, goals) = held_out_quality(
            model, maze, config.eval_pairs, config.eval_seed
        )
        losses = info["epoch_loss"]
        figures = {
            "loss": plot_curve(
                range(1, len(losses) + 1),
                losses,
                xlabel="epoch",
                ylabel="epsilon MSE",
                title="diffusion training loss",
            ),
            "samples": plot_plans(
                maze,
                plans[:16, :, :2],
                starts[:16],
                goals[:16],
                title="16 generated trajectories, held-out start/goal pairs",
            ),
        }
        value = {**model.checkpoint(), "quality": quality, "epoch_loss": losses}
        metadata = {
            **quality,
            "final_epoch_loss": losses[-1],
            "train_seconds": info["wall_seconds"],
            "max_step_allowed_m": max_plan_step(),
        }
        return StageResult(value=value, metadata=metadata, figures=figures)

    params = {**config.model_dump(), **maze_file_digest("maze", config.maze, maze)}
    return materialize(context, mlflow, config=params, compute=compute)


WallSafetyFields = library_config(WallSafetyConfig, name="WallSafetyFields")
"""The wall levers of the single-robot sampler, as `WallSafetyConfig` takes them."""


class DiffusionCheckConfig(EdgeConfig):
    """diffusion_checkpoint_plan_quality: held-out trips sampled as the pipeline samples
    single-robot plans (the wall levers below), and the bounds their plans must keep."""

    OP: ClassVar[str] = "diffusion_checkpoint_plan_quality"
    maze: str = Field("paper", description="Maze of the held-out trips.")
    pairs: int = Field(
        400, ge=1, description="Held-out trips of the maze-navigation task (not training pairs)."
    )
    seed: int = Field(
        20_261_218, ge=0, description="Seed of the held-out trips and of the sampler's noise."
    )
    wall_safety: WallSafetyFields = Field(
        default_factory=WallSafetyFields,
        description="The sampler's wall levers, as the planning of single robots takes them.",
    )
    min_wall_safe: float = Field(
        0.98,
        ge=0,
        le=1,
        description="Least share of plans whose body clears every wall along every step.",
    )
    min_within_limits: float = Field(
        0.98, ge=0, le=1, description="Least share of plans within the car's measured limits."
    )
    max_wall_contact: float = Field(
        0.05, ge=0, le=1, description="Largest share of timesteps within rho_obs of a wall."
    )
    max_step_factor: float = Field(
        1.5, gt=0, description="Largest step, in top speed x control period."
    )
    max_step_ratio: float = Field(
        3.0, gt=1, description="Largest step over its plan's median step (no jump)."
    )


def plan_quality_passed(q: dict, config: DiffusionCheckConfig) -> bool:
    """Whether held-out plans' figures `q` keep every bound of the check."""
    return bool(
        q["start_error_m"] < 1e-4
        and q["goal_error_m"] < 1e-4
        and q["wall_safe_share"] >= config.min_wall_safe
        and q["within_limits_share"] >= config.min_within_limits
        and q["wall_contact_share"] <= config.max_wall_contact
        and q["max_step_m"] <= max_plan_step(config.max_step_factor)
        and q["max_step_ratio"] <= config.max_step_ratio
    )


# Not blocking: another maze or profile may fall short of these targets, and the experiment
# downstream should still run and show its numbers beside the failure.
@dg.asset_check(asset=diffusion_checkpoint, name="plan_quality")
def diffusion_plan_quality(
    config: DiffusionCheckConfig, diffusion_checkpoint: dict
) -> dg.AssetCheckResult:
    """Held-out plans, sampled with the wall levers, end exactly at start and goal, keep the
    body off every wall along every step, stay within the car's measured limits, take
    car-sized steps and never jump (no step over max_step_ratio times its plan's median)."""
    maze = config.checked_maze("maze")
    levers = config.library(config.wall_safety.to_library)
    model = from_checkpoint(diffusion_checkpoint)
    starts, goals = held_out_trips(maze, config.pairs, config.seed)
    quality, _ = held_out_validity(
        model,
        maze,
        starts,
        goals,
        levers,
        seed=config.seed,
        max_step=max_plan_step(),
        dynamics=car_dynamics(),
    )
    # The config apart from the figures (max_step_ratio names both), its levers flattened.
    settings = {**config.model_dump(exclude={"wall_safety"}), **config.wall_safety.model_dump()}
    metadata = {**quality, **{f"config.{k}": v for k, v in settings.items()}}
    return dg.AssetCheckResult(passed=plan_quality_passed(quality, config), metadata=metadata)
