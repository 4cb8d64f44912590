"""Stage 3: the trajectory diffusion model trained on the trajectories asset."""

from typing import Annotated, ClassVar, Literal

import dagster as dg
from annotated_types import Ge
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
from pipeline.defaults import library_field
from pipeline.edge import EdgeConfig, field_error, maze_file_digest, upstream_metadata
from pipeline.stage import StageResult, materialize
from pipeline.storage import load_upstream
from pipeline.tracking import MlflowTracking


class DiffusionStageConfig(EdgeConfig):
    """diffusion_checkpoint: the Temporal U-Net DDPM; defaults are the paper profile."""

    OP: ClassVar[str] = "diffusion_checkpoint"

    # Defaults and descriptions are DiffusionConfig's (pipeline/defaults.py); the held-out
    # evaluation below is this stage's own.
    n_steps: int = library_field(DiffusionConfig, "n_steps", ge=1)
    schedule: Literal["linear", "cosine"] = library_field(
        DiffusionConfig, "schedule", description="Noise schedule."
    )
    prediction: Literal["sample", "epsilon", "v"] = library_field(DiffusionConfig, "prediction")
    knots: int = library_field(DiffusionConfig, "knots", ge=0)
    end_weight: float = library_field(DiffusionConfig, "end_weight", gt=0)
    arrive_at_rest: bool = library_field(DiffusionConfig, "arrive_at_rest")
    line_residual: bool = library_field(DiffusionConfig, "line_residual")
    smoothing: float = library_field(DiffusionConfig, "smoothing", ge=0)
    dim: int = library_field(DiffusionConfig, "dim", ge=1)
    dim_mults: list[Annotated[int, Ge(1)]] = library_field(
        DiffusionConfig, "dim_mults", min_length=1
    )
    epochs: int = library_field(DiffusionConfig, "epochs", ge=1)
    batch_size: int = library_field(
        DiffusionConfig, "batch_size", ge=1, description="Trajectories per step."
    )
    learning_rate: float = library_field(
        DiffusionConfig, "learning_rate", gt=0, description="Adam learning rate."
    )
    ema_decay: float = library_field(DiffusionConfig, "ema_decay", ge=0, lt=1)
    seed: int = library_field(
        DiffusionConfig, "seed", ge=0, description="Seed of initialisation and batches."
    )
    maze: str = Field("paper", description="Maze of the held-out evaluation pairs.")
    eval_pairs: int = Field(
        400,
        ge=1,
        description="Held-out start/goal pairs for the quality check (enough to show rare "
        "jumps; docs/decisions.md, 'Diffusion').",
    )
    eval_seed: int = Field(
        20_261_218,
        ge=0,
        description="Seed of the held-out pairs and their noise; no setting was tuned on it.",
    )

    def to_library(self) -> DiffusionConfig:
        return DiffusionConfig(
            n_steps=self.n_steps,
            schedule=self.schedule,
            prediction=self.prediction,
            knots=self.knots,
            end_weight=self.end_weight,
            arrive_at_rest=self.arrive_at_rest,
            line_residual=self.line_residual,
            smoothing=self.smoothing,
            dim=self.dim,
            dim_mults=tuple(self.dim_mults),
            epochs=self.epochs,
            batch_size=self.batch_size,
            learning_rate=self.learning_rate,
            ema_decay=self.ema_decay,
            seed=self.seed,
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


def _zero_is_none(name: str, description: str):
    """A WallSafetyConfig field whose None (off) is 0 in Dagster's config."""
    return library_field(
        WallSafetyConfig, name, encode=lambda value: value or 0.0, ge=0, description=description
    )


class WallSafetyFields(dg.Config):
    """The wall levers of the single-robot sampler (`WallSafetyConfig`; 0 / 1: off)."""

    clearance_scale: float = library_field(WallSafetyConfig, "clearance_scale", ge=0)
    clearance_margin: float = library_field(WallSafetyConfig, "clearance_margin", gt=0)
    clearance_cap: float = _zero_is_none(
        "clearance_cap", "Cap of each state's wall shortfall, in margins; 0: uncapped."
    )
    window: float = library_field(WallSafetyConfig, "window", ge=0, le=1)
    smooth_shift: bool = library_field(WallSafetyConfig, "smooth_shift")
    projection_window: float = library_field(WallSafetyConfig, "projection_window", ge=0, le=1)
    max_gradient: float = _zero_is_none(
        "max_gradient", "Clip each state's shift to this norm (normalised); 0: off."
    )
    candidates: int = library_field(WallSafetyConfig, "candidates", ge=1)
    attempts: int = library_field(WallSafetyConfig, "attempts", ge=1)
    max_route_ratio: float = _zero_is_none(
        "max_route_ratio",
        "A plan longer than this times the body's shortest route is sampled again; 0: no bound.",
    )

    def to_library(self) -> WallSafetyConfig:
        return WallSafetyConfig(
            **{
                **self.model_dump(),
                "clearance_cap": self.clearance_cap or None,
                "max_gradient": self.max_gradient or None,
                "max_route_ratio": self.max_route_ratio or None,
            }
        )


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
