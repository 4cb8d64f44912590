"""Config validated at the edge: one line naming op, field and what is accepted, no compute."""

import typing

import annotated_types
import dagster as dg
import pydantic
import pytest
from mlflow import MlflowClient

from pipeline import home
from pipeline.assets.coordination import MappoCheckConfig, MappoCriticConfig
from pipeline.assets.diffusion import (
    DiffusionCheckConfig,
    DiffusionStageConfig,
    diffusion_checkpoint,
)
from pipeline.assets.planning import (
    GuidedPlansConfig,
    InterferenceCheckConfig,
    StrictSuccessCheckConfig,
    guided_plans,
)
from pipeline.assets.single_agent import (
    PolicyCheckConfig,
    PolicyConfig,
    TrajectoriesConfig,
    single_agent_policy,
)
from pipeline.definitions import defs
from pipeline.edge import ConfigFieldError, EdgeConfig
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

CONFIGS = [
    PolicyConfig,
    PolicyCheckConfig,
    TrajectoriesConfig,
    DiffusionStageConfig,
    DiffusionCheckConfig,
    MappoCriticConfig,
    MappoCheckConfig,
    GuidedPlansConfig,
    InterferenceCheckConfig,
]


@pytest.mark.parametrize(
    ("config", "field", "value", "accepted"),
    [
        (PolicyConfig, "ppo.total_steps", 0, "greater than or equal to 1"),
        (PolicyConfig, "ppo.learning_rate", 0.0, "greater than 0"),
        (PolicyConfig, "ppo.gamma", 1.5, "less than or equal to 1"),
        (PolicyCheckConfig, "min_success", 1.5, "less than or equal to 1"),
        (TrajectoriesConfig, "horizon", 1, "greater than or equal to 2"),
        (TrajectoriesConfig, "corner_share", -0.1, "greater than or equal to 0"),
        (TrajectoriesConfig, "corners", [[0.0, 0.0]], "at least 2 items"),
        (DiffusionStageConfig, "ema_decay", 1.0, "less than 1"),
        (DiffusionStageConfig, "dim_mults", [1, 0], "greater than or equal to 1"),
        (DiffusionStageConfig, "schedule", "cubic", "'linear' or 'cosine'"),
        (DiffusionStageConfig, "clip_x0", -1.0, "greater than 0"),
        (MappoCriticConfig, "num_envs", -3, "greater than or equal to 1"),
        (MappoCriticConfig, "team_sizes", [4, 1], "greater than or equal to 2"),
        (MappoCriticConfig, "env.target_distance", [1.0], "at least 2 items"),
        (GuidedPlansConfig, "guidance.scale", -1.0, "greater than or equal to 0"),
        (GuidedPlansConfig, "guidance.window", 2.0, "less than or equal to 1"),
        (
            GuidedPlansConfig,
            "methods",
            ["greedy"],
            "accepted: ['baseline', 'guided', 'guided_clearance', 'collision_cost'",
        ),
        (GuidedPlansConfig, "success_methods", ["magic"], "unknown ['magic']"),
        (StrictSuccessCheckConfig, "methods", ["greedy"], "unknown ['greedy']; accepted: ["),
        (GuidedPlansConfig, "retiming.separation", 0.0, "greater than 0"),
        (GuidedPlansConfig, "repeats", 0, "greater than or equal to 1"),
        (GuidedPlansConfig, "guidance.space", "x0", "'noisy' or 'clean'"),
        (GuidedPlansConfig, "guidance.ascent_steps", 0, "greater than or equal to 1"),
        (GuidedPlansConfig, "sampling_steps", 0, "greater than or equal to 1"),
    ],
)
def test_a_value_out_of_bounds_is_one_line_naming_op_and_field(config, field, value, accepted):
    *parents, name = field.split(".")
    values = {name: value}
    for parent in reversed(parents):
        values = {parent: values}
    with pytest.raises(ConfigFieldError) as info:
        config(**values)
    message = str(info.value)
    assert message.startswith(f"{config.OP}.config.{field}"), message
    assert f"= {value!r}" in message or f"= {value[-1]!r}" in message, message
    assert accepted in message and "\n" not in message


POSITIONS = {"env.offsets"}


def _numeric_without_bounds(config: type, prefix: str = "") -> list[str]:
    """The dotted names of config's numeric fields (nested configs, lists and optionals
    too) whose type carries no bound."""

    def bounded(hint) -> bool:
        if isinstance(hint, annotated_types.BaseMetadata):
            return True
        return any(
            bounded(part) for part in (*typing.get_args(hint), *getattr(hint, "__metadata__", ()))
        )

    def numeric(hint) -> bool:
        return hint in (int, float) or any(numeric(part) for part in typing.get_args(hint))

    missing = []
    for name, info in config.model_fields.items():
        hint = info.annotation
        if isinstance(hint, type) and issubclass(hint, pydantic.BaseModel):
            missing += _numeric_without_bounds(hint, f"{prefix}{name}.")
        elif numeric(hint) and not (bounded(hint) or any(map(bounded, info.metadata))):
            missing.append(f"{prefix}{name}")
    return missing


def test_every_numeric_field_of_every_stage_declares_its_bounds():
    """A new knob without bounds would fail deep inside numpy or torch, not at the edge."""
    for config in CONFIGS:
        assert issubclass(config, EdgeConfig) and config.OP, config
        # Positions in the plane take any real number (the formation's offsets).
        unbounded = set(_numeric_without_bounds(config)) - POSITIONS
        assert unbounded == set(), config.__name__


def test_each_config_names_an_op_of_the_code_location():
    ops = {key.to_user_string() for key in defs.resolve_asset_graph().get_all_asset_keys()}
    ops |= {
        f"{check.asset_key.to_user_string()}_{check.name}"
        for check in defs.resolve_asset_graph().asset_check_keys
    }
    assert {config.OP for config in CONFIGS} <= ops


def test_cross_field_errors_of_the_library_name_the_op():
    with pytest.raises(ConfigFieldError, match=r"^guided_plans\.config: success_repeats must"):
        config = GuidedPlansConfig(repeats=10, success_repeats=5)
        config.library(config.to_library)
    with pytest.raises(ConfigFieldError, match=r"^mappo_critic\.config: target_distance"):
        config = MappoCriticConfig(env={"target_distance": [30.0, 5.0]})
        config.library(config.to_library)
    # Ascent steps are a clean-space setting: the noisy guide says how to set it.
    with pytest.raises(ConfigFieldError, match=r"^guided_plans\.config: ascent_steps = 4 needs"):
        config = GuidedPlansConfig(guidance={"space": "noisy"})
        config.library(config.to_library)


@pytest.mark.parametrize(
    ("maze", "accepted"),
    [
        (
            "nowhere",
            "unknown maze name 'nowhere'; shipped mazes: ['paper', 'twin'], or give the path of a "
            ".yaml file",
        ),
        ("/no/such/maze.yaml", "maze file not found: /no/such/maze.yaml"),
    ],
)
def test_an_unknown_or_missing_maze_fails_before_training(maze, accepted):
    config = PolicyConfig(env={"maze": maze})
    with pytest.raises(ConfigFieldError) as info:
        config.checked_maze("env.maze")
    assert str(info.value) == (
        f"single_agent_policy.config.env.maze = {maze!r} is not accepted: {accepted}"
    )


def materialize(instance, assets, ops, selection=None):
    return dg.materialize(
        assets,
        instance=instance,
        selection=selection,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={"ops": ops},
        raise_on_error=False,
    )


def mlflow_runs() -> list:
    client = MlflowClient(tracking_uri=home.mlflow_tracking_uri())
    experiment = client.get_experiment_by_name("mrdiff")
    return [] if experiment is None else client.search_runs([experiment.experiment_id])


def test_a_bad_value_in_a_run_fails_the_step_before_compute(instance):
    result = materialize(
        instance,
        [single_agent_policy],
        {"single_agent_policy": {"config": {"env": {"maze": "nowhere"}}}},
    )
    assert not result.success
    error = result.failure_data_for_node("single_agent_policy").error
    assert error.cause.cls_name == "ConfigFieldError"
    assert "single_agent_policy.config.env.maze = 'nowhere'" in error.cause.message
    assert mlflow_runs() == []  # no MLflow run opened, nothing stored
    assert not (home.store_root() / "single_agent_policy").exists()


def test_a_choice_outside_a_literal_is_refused_before_the_run_starts(instance):
    with pytest.raises(dg.DagsterInvalidConfigError) as info:
        materialize(
            instance,
            [diffusion_checkpoint],
            {"diffusion_checkpoint": {"config": {"prediction": "velocity"}}},
        )
    assert "root:ops:diffusion_checkpoint:config:prediction" in str(info.value)
    assert "Literal['epsilon', 'sample', 'v']" in str(info.value)
    assert instance.get_runs() == []


def test_a_horizon_the_unet_cannot_take_fails_before_training(instance):
    instance.report_runless_asset_event(
        dg.AssetMaterialization("trajectories", metadata={"horizon": 175})
    )
    result = materialize(
        instance,
        [diffusion_checkpoint],
        {"diffusion_checkpoint": {"config": {"dim_mults": [1, 2, 4], "knots": 0}}},
    )
    assert not result.success
    message = result.failure_data_for_node("diffusion_checkpoint").error.cause.message
    assert "trajectories.config.horizon = 175 is not accepted" in message
    assert "must be a multiple of 4" in message
    assert mlflow_runs() == []


def test_knots_the_unet_cannot_take_fail_before_training(instance):
    result = materialize(
        instance, [diffusion_checkpoint], {"diffusion_checkpoint": {"config": {"knots": 30}}}
    )
    assert not result.success
    message = result.failure_data_for_node("diffusion_checkpoint").error.cause.message
    assert "diffusion_checkpoint.config.knots = 30 is not accepted" in message
    assert "must be a multiple of 4" in message
    assert mlflow_runs() == []


def test_a_start_outside_the_arena_names_the_scenario_entry(instance, tmp_path):
    scenario = tmp_path / "walled.yaml"
    # Robot 1 starts 1 m left of x = -15: outside the arena, in the outer wall.
    scenario.write_text(
        "name: walled\nstart: [-15, -11]\ngoal: [11, 11]\n"
        "offsets: [[1, 0], [-1, 0], [0, 1], [0, -1]]\n"
    )
    ops = {"guided_plans": {"config": {"scenarios": [str(scenario)]}}}
    result = materialize(instance, [guided_plans], ops)
    assert not result.success
    message = result.failure_data_for_node("guided_plans").error.cause.message
    assert f"guided_plans.config.scenarios = {str(scenario)!r} is not accepted" in message
    assert "robot 1's start [-16.0, -11.0] lies outside the arena" in message
    assert "its clearance is -1.000 m" in message
    assert mlflow_runs() == []


def test_a_problem_of_own_goals_refuses_the_critics_methods_before_planning(instance, tmp_path):
    problem = tmp_path / "swap.yaml"
    problem.write_text(
        "name: swap\nrobots:\n  - {start: [-11, -11], goal: [11, 11]}\n"
        "  - {start: [11, 11], goal: [-11, -11]}\n"
    )
    ops = {"guided_plans": {"config": {"scenarios": ["paper", str(problem)]}}}
    result = materialize(instance, [guided_plans], ops)
    assert not result.success
    message = result.failure_data_for_node("guided_plans").error.cause.message
    assert f"guided_plans.config.scenarios = {str(problem)!r} is not accepted" in message
    assert "scenario 'swap' gives each robot its own goal, and methods ['guided'," in message
    assert mlflow_runs() == []
