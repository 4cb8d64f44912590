"""benchmarks/seed_robustness.py: the per-seed config and the summary over seeds by hand."""

import importlib.util
from pathlib import Path

import pytest
import yaml

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "seed_robustness.py"
spec = importlib.util.spec_from_file_location("seed_robustness", SCRIPT)
seed_robustness = importlib.util.module_from_spec(spec)
spec.loader.exec_module(seed_robustness)


def test_each_seed_sets_both_training_seeds_and_nothing_else():
    profile = yaml.safe_load((SCRIPT.parent.parent / "configs" / "paper.yaml").read_text())
    seeded = seed_robustness.seeded_config(profile, 7)
    for op in ("diffusion_checkpoint", "mappo_critic"):
        assert seeded["ops"][op]["config"]["seed"] == 7
        assert profile["ops"][op]["config"]["seed"] == 0  # the profile itself is untouched
        rest = {k: v for k, v in seeded["ops"][op]["config"].items() if k != "seed"}
        assert rest == {k: v for k, v in profile["ops"][op]["config"].items() if k != "seed"}
    others = set(profile["ops"]) - {"diffusion_checkpoint", "mappo_critic"}
    assert all(seeded["ops"][op] == profile["ops"][op] for op in others)


def test_the_summary_over_seeds_is_the_mean_and_sample_std_of_the_drops():
    def row(seed, delta, obs):
        keys = {"scenario": "paper", "method": "guided"}
        return {"seed": seed, **keys, "r_agent_delta": delta, "r_obs_delta": obs}

    (summary,) = seed_robustness.over_seeds(
        [row(0, -60.0, 1.0), row(1, -30.0, 0.0), row(2, -30.0, 0.5)]
    )
    assert summary["seeds"] == 3
    assert summary["r_agent_delta_mean"] == pytest.approx(-40.0)
    assert summary["r_agent_delta_std"] == pytest.approx(300**0.5)  # deviations -20, 10, 10
    assert summary["r_agent_delta_max"] == -30.0 and summary["every_seed_negative"]
    assert summary["r_obs_delta_mean"] == pytest.approx(0.5)
    (mixed,) = seed_robustness.over_seeds([row(0, -5.0, 0.0), row(1, 2.0, 0.0)])
    assert not mixed["every_seed_negative"]


def test_the_critic_and_scenario_overrides_touch_only_their_fields():
    profile = yaml.safe_load((SCRIPT.parent.parent / "configs" / "paper.yaml").read_text())
    joint = seed_robustness.with_overrides(profile, "joint", ["paper"])
    assert joint["ops"]["mappo_critic"]["config"]["critic"] == "joint"
    assert joint["ops"]["guided_plans"]["config"]["scenarios"] == ["paper"]
    assert profile["ops"]["mappo_critic"]["config"]["critic"] == "set"  # untouched
    assert seed_robustness.with_overrides(profile, None, None) == profile
    for op in ("mappo_critic", "guided_plans"):
        rest = {
            k: v for k, v in joint["ops"][op]["config"].items() if k not in ("critic", "scenarios")
        }
        assert rest == {
            k: v
            for k, v in profile["ops"][op]["config"].items()
            if k not in ("critic", "scenarios")
        }
