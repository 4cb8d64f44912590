"""One home for each default: the library dataclasses, the Dagster stage configs and
configs/paper.yaml agree, for every op of the code location (pipeline/defaults.py)."""

import dataclasses
import inspect
import typing
from pathlib import Path

import pytest
import yaml

from pipeline.defaults import field_docstrings, library_field, library_value
from pipeline.definitions import defs

PAPER = yaml.safe_load((Path(__file__).parents[1] / "configs" / "paper.yaml").read_text())["ops"]


def _stage_configs() -> dict[str, type]:
    """op name -> its Dagster Config class, for every asset and check that takes one."""
    configs = {}
    for assets_def in defs.get_repository_def().asset_graph.assets_defs:
        node = assets_def.node_def
        parameter = inspect.signature(node.compute_fn.decorated_fn).parameters.get("config")
        if parameter is not None:
            configs[node.name] = parameter.annotation
    return configs


CONFIGS = _stage_configs()
WITH_LIBRARY = sorted(op for op, cls in CONFIGS.items() if hasattr(cls, "to_library"))


def test_the_code_location_has_the_stage_configs_this_test_covers():
    assert {
        "single_agent_policy",
        "trajectories",
        "diffusion_checkpoint",
        "mappo_critic",
        "guided_plans",
    } <= set(WITH_LIBRARY)
    assert set(PAPER) == set(CONFIGS), "configs/paper.yaml and the code location's ops differ"


@pytest.mark.parametrize("op", sorted(CONFIGS))
def test_paper_yaml_holds_exactly_the_dagster_defaults(op):
    assert PAPER[op]["config"] == CONFIGS[op]().model_dump()


@pytest.mark.parametrize("op", WITH_LIBRARY)
def test_the_dagster_defaults_build_the_library_default(op):
    cls = CONFIGS[op]
    library = typing.get_type_hints(cls.to_library)["return"]
    # A library user calling Library() trains what `make run` trains.
    assert cls().to_library() == library()


@pytest.mark.parametrize("op", sorted(CONFIGS))
def test_every_field_says_what_it_is(op):
    for name, field in CONFIGS[op].model_fields.items():
        assert field.description, f"{op}.config.{name} has no description"


def test_the_lambda_sweep_shares_guided_plans_defaults():
    from pipeline.assets.sweep import LambdaSweepConfig

    sweep, plans = LambdaSweepConfig(), CONFIGS["guided_plans"]()
    for name in ("repeats", "guidance_window", "max_gradient", "guidance_space", "ascent_steps"):
        assert getattr(sweep, name) == getattr(plans, name), name
    for name, field in LambdaSweepConfig.model_fields.items():
        assert field.description, f"lambda_sweep.config.{name} has no description"


@dataclasses.dataclass(frozen=True)
class Inner:
    rate: float = 0.5
    """How fast, per second."""
    span: tuple[float, float] = (1.0, 2.0)
    """Shortest and longest span (m)."""


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner = dataclasses.field(default_factory=lambda: Inner(rate=0.25))
    steps: int = 10
    clip: float | None = None
    """Clip, None: off."""


def test_library_field_takes_default_and_docstring_from_the_dataclass():
    assert field_docstrings(Inner) == {
        "rate": "How fast, per second.",
        "span": "Shortest and longest span (m).",
    }
    assert library_value(Outer, "inner.rate") == (0.25, Inner, "rate")  # the outer's default
    rate = library_field(Outer, "inner.rate", gt=0)
    assert (rate.default, rate.description) == (0.25, "How fast, per second.")
    assert rate.metadata[0].gt == 0
    low = library_field(Outer, "inner.span.0", description="Shortest span (m).")
    assert (low.default, low.description) == (1.0, "Shortest span (m).")
    clip = library_field(Outer, "clip", encode=lambda c: c or 0.0, description="0: off.")
    assert (clip.default, clip.description) == (0.0, "0: off.")


def test_library_field_refuses_an_unknown_path_and_a_missing_description():
    with pytest.raises(AttributeError, match=r"Outer has no field 'inner.speed' \(at 'speed'\)"):
        library_field(Outer, "inner.speed")
    with pytest.raises(ValueError, match="Outer.steps has no docstring"):
        library_field(Outer, "steps")
    assert library_field(Outer, "steps", description="Steps.").default == 10
