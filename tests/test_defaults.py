"""One home for each default: the Dagster stage configs are derived from the library
dataclasses (pipeline/defaults.py), so the defaults, the launchpad and a library user
calling ``Library()`` agree for every op, and a profile carries only what differs."""

import dataclasses
from pathlib import Path
from typing import Annotated, Literal

import annotated_types
import pydantic
import pytest
import yaml

from pipeline.defaults import field_docstrings, library_config, library_field, library_value
from pipeline.edge import ConfigFieldError, EdgeConfig
from pipeline.profile import resolved, stage_configs

CONFIGS = Path(__file__).parents[1] / "configs"
PAPER = yaml.safe_load((CONFIGS / "paper.yaml").read_text())
SMOKE = yaml.safe_load((CONFIGS / "smoke.yaml").read_text())
STAGES = stage_configs()
DERIVED = sorted(op for op, cls in STAGES.items() if getattr(cls, "LIBRARY_DEFAULT", None))


def test_the_code_location_has_the_stage_configs_this_test_covers():
    assert {
        "single_agent_policy",
        "trajectories",
        "diffusion_checkpoint",
        "mappo_critic",
        "guided_plans",
        "executed_plans",
    } <= set(DERIVED)


@pytest.mark.parametrize("op", DERIVED)
def test_the_dagster_defaults_build_the_library_default(op):
    cls = STAGES[op]
    library = type(cls.LIBRARY_DEFAULT)
    # A library user calling Library() trains what `make run` trains.
    assert cls().to_library() == cls.LIBRARY_DEFAULT == library()


def _leaves(value, path=""):
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _leaves(item, f"{path}.{key}" if path else key)
    else:
        yield path, value


def test_the_paper_profile_is_the_defaults_and_the_smoke_profile_only_what_differs():
    assert PAPER == {"ops": {}}
    defaults = resolved({})
    for op, entry in SMOKE["ops"].items():
        given = dict(_leaves(entry["config"]))
        default = dict(_leaves(defaults[op]["config"]))
        same = [path for path, value in given.items() if default[path] == value]
        assert same == [], f"configs/smoke.yaml repeats defaults of {op}: {same}"


def test_a_profile_resolves_to_every_field_and_refuses_an_unknown_op():
    smoke = resolved(SMOKE)
    assert smoke["guided_plans"]["config"]["retiming"]["restarts"] == 2  # the profile's
    assert smoke["guided_plans"]["config"]["retiming"]["separation"] == 0.7  # the default's
    assert smoke["single_agent_policy"]["config"]["ppo"]["gamma"] == 0.99
    with pytest.raises(ConfigFieldError, match=r"names ops \['guided_plan'\]; accepted: \["):
        resolved({"ops": {"guided_plan": {"config": {}}}})
    with pytest.raises(ConfigFieldError, match=r"^guided_plans\.config\.repeats = 0"):
        resolved({"ops": {"guided_plans": {"config": {"repeats": 0}}}})


def _descriptions_missing(cls: type, prefix: str = "") -> list[str]:
    missing = []
    for name, field in cls.model_fields.items():
        if not field.description:
            missing.append(f"{prefix}{name}")
        hint = field.annotation
        if isinstance(hint, type) and issubclass(hint, pydantic.BaseModel):
            missing += _descriptions_missing(hint, f"{prefix}{name}.")
    return missing


@pytest.mark.parametrize("op", sorted(STAGES))
def test_every_field_says_what_it_is(op):
    assert _descriptions_missing(STAGES[op]) == []


def test_the_lambda_sweep_shares_the_value_guide_defaults():
    from pipeline.assets.sweep import LambdaSweepConfig

    sweep, plans = LambdaSweepConfig(), STAGES["guided_plans"]()
    assert sweep.repeats == plans.repeats
    for name in ("window", "max_gradient", "space", "ascent_steps"):
        assert getattr(sweep.guidance, name) == getattr(plans.guidance, name), name
    assert "scale" not in type(sweep.guidance).model_fields  # each partition's own
    assert _descriptions_missing(LambdaSweepConfig) == []


@dataclasses.dataclass(frozen=True)
class Inner:
    rate: Annotated[float, annotated_types.Gt(0)] = 0.5
    """How fast, per second."""
    span: tuple[float, float] = (1.0, 2.0)
    """Shortest and longest span (m)."""
    kinds: tuple[Literal["a", "b"], ...] = ("a",)
    """Which kinds."""


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner = dataclasses.field(default_factory=lambda: Inner(rate=0.25))
    """The inner part."""
    steps: int = 10
    """Steps."""
    clip: Annotated[float, annotated_types.Gt(0)] | None = None
    """Clip, None: off."""
    threads: int = 2
    """A machine setting."""


class OuterConfig(library_config(Outer, exclude=["threads", "inner.kinds"], base=EdgeConfig)):
    OP = "outer"


def test_a_derived_config_nests_as_the_dataclass_and_builds_it_back():
    config = OuterConfig()
    assert config.model_dump() == {
        "inner": {"rate": 0.25, "span": [1.0, 2.0]},
        "steps": 10,
        "clip": None,
    }
    assert OuterConfig.model_fields["steps"].description == "Steps."
    assert OuterConfig.model_fields["inner"].description == "The inner part."
    built = OuterConfig(inner={"span": [0.0, 3.0]}, clip=0.5).to_library()
    # The outer's default of the inner (rate 0.25), the excluded fields the library's.
    assert built == Outer(inner=Inner(rate=0.25, span=(0.0, 3.0)), clip=0.5)
    assert isinstance(built.inner.span, tuple)


def test_a_derived_config_checks_the_bounds_and_lengths_of_the_types():
    with pytest.raises(
        ConfigFieldError, match=r"^outer\.config\.inner\.rate = 0\.0 .*greater than 0"
    ):
        OuterConfig(inner={"rate": 0.0})
    with pytest.raises(
        ConfigFieldError, match=r"^outer\.config\.inner\.span = \[1\.0\] .*at least 2"
    ):
        OuterConfig(inner={"span": [1.0]})
    with pytest.raises(ConfigFieldError, match=r"^outer\.config\.clip = -1\.0 .*greater than 0"):
        OuterConfig(clip=-1.0)
    choices = library_config(Inner)
    with pytest.raises(pydantic.ValidationError, match=r"unknown \['c'\]; accepted: \['a', 'b'\]"):
        choices(kinds=["a", "c"])


def test_a_derived_config_refuses_an_undocumented_field_and_an_unknown_exclusion():
    @dataclasses.dataclass(frozen=True)
    class Bare:
        steps: int = 1

    with pytest.raises(ValueError, match="Bare.steps has no docstring"):
        library_config(Bare)
    with pytest.raises(ValueError, match=r"Outer has no fields \['speed'\] to exclude"):
        library_config(Outer, exclude=["speed"])


def test_library_field_takes_default_and_docstring_from_the_dataclass():
    assert field_docstrings(Inner)["rate"] == "How fast, per second."
    assert library_value(Outer, "inner.rate") == (0.25, Inner, "rate")  # the outer's default
    rate = library_field(Outer, "inner.rate", gt=0)
    assert (rate.default, rate.description) == (0.25, "How fast, per second.")
    assert rate.metadata[0].gt == 0
    with pytest.raises(AttributeError, match=r"Outer has no field 'inner.speed' \(at 'speed'\)"):
        library_field(Outer, "inner.speed")


@pytest.mark.parametrize("profile", ["paper.yaml", "smoke.yaml", "own_maze.yaml"])
def test_the_shipped_profiles_are_accepted_by_the_main_job(profile):
    import dagster as dg

    from pipeline.definitions import defs

    run_config = yaml.safe_load((CONFIGS / profile).read_text())
    dg.validate_run_config(defs.resolve_implicit_global_asset_job_def(), run_config)
