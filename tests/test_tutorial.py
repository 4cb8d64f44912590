"""docs/tutorial_own_maze.md, run as it is written: its maze and scenario files, its oracle
output, its Python block, its error message and the config its command runs (and the
README's short version of it).

Everything is taken from the markdown, so the test fails when the page goes stale. The
pipeline itself is not run here (CI runs the smoke profile); its run config is validated
against the job's config schema instead.
"""

import re
import shlex
from pathlib import Path

import numpy as np
import pytest
import yaml

from mrdiff.evaluation.oracle import TIMINGS, oracle_metrics
from mrdiff.maze import load_maze
from mrdiff.scenarios.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "tutorial_own_maze.md"
CONFIG = "configs/own_maze.yaml"


def fenced_blocks(text: str) -> list[tuple[str, str, str]]:
    """(language, the last prose line before the fence, content) of every fenced block."""
    blocks, prose, lines = [], "", iter(text.splitlines())
    for line in lines:
        if line.startswith("```"):
            body = []
            for inner in lines:
                if inner.startswith("```"):
                    break
                body.append(inner)
            blocks.append((line[3:].strip(), prose, "\n".join(body) + "\n"))
        elif line.strip():
            prose = line
    return blocks


BLOCKS = fenced_blocks(DOC.read_text())


def only(language: str, contains: str) -> str:
    """The one block of `language` whose preceding line or content contains `contains`."""
    found = [body for lang, prose, body in BLOCKS if lang == language and contains in prose + body]
    assert len(found) == 1, f"expected one {language} block with {contains!r}, found {len(found)}"
    return found[0]


def saved_files() -> dict[str, str]:
    """File name -> content of each 'Save this as `NAME`' block."""
    files = {}
    for lang, prose, body in BLOCKS:
        match = re.search(r"Save this as `([^`]+)`", prose)
        if match:
            assert lang == "yaml", f"{match[1]} is saved from a {lang!r} block"
            files[match[1]] = body
    return files


@pytest.fixture
def tutorial_dir(tmp_path, monkeypatch) -> Path:
    """The tutorial's files written into a fresh directory, which is the working directory
    (the tutorial runs from the repository root; its paths are relative)."""
    for name, body in saved_files().items():
        (tmp_path / name).write_text(body)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_page_saves_a_maze_and_a_scenario_that_names_it():
    files = saved_files()
    assert set(files) == {"my_maze.yaml", "my_scenario.yaml"}
    assert yaml.safe_load(files["my_scenario.yaml"])["maze"] == "my_maze.yaml"


def test_the_maze_and_scenario_load_and_validate(tutorial_dir):
    scenario = load_scenario("my_scenario.yaml")
    maze = load_maze(scenario.maze)
    assert (maze.name, scenario.name, scenario.n_robots) == ("rooms", "doorway", 4)
    scenario.validate(maze)
    assert maze.sdf(np.concatenate([scenario.starts(), scenario.goals()])).min() >= 0.254


def test_the_oracle_output_is_what_the_oracle_gives(tutorial_dir):
    scenario = load_scenario("my_scenario.yaml")
    maze = load_maze(scenario.maze)
    shown = {}
    for line in only("text", "R_agent %").splitlines()[1:]:
        maze_name, scenario_name, timing, r_agent, r_obs, min_sep, path = line.split()
        assert (maze_name, scenario_name) == (maze.name, scenario.name)
        shown[timing] = [float(v) for v in (r_agent, r_obs, min_sep, path)]
    assert set(shown) == set(TIMINGS)
    for timing in TIMINGS:
        metrics = oracle_metrics(
            maze, scenario.starts(), scenario.goals(), horizon=176, timing=timing
        )
        keys = ("r_agent", "r_obs", "min_separation_m", "path_length_m")
        digits = (1, 1, 2, 1)
        assert shown[timing] == [round(metrics[k], d) for k, d in zip(keys, digits, strict=True)]
    # The page's point: the robots share the door, and spanning the horizon shows it.
    assert shown["span"][0] > shown["rest"][0] > 0.0
    assert shown["span"][2] < 0.508
    command = only("bash", "interference_oracle")
    assert "--scenarios my_scenario.yaml" in command
    _, flag, module = shlex.split(command)[:3]
    assert flag == "-m" and (ROOT / (module.replace(".", "/") + ".py")).is_file()


def test_the_python_block_runs_and_its_plans_reach_the_goals(tutorial_dir, capsys):
    code = only("python", "oracle_plans")
    namespace: dict = {}
    exec(compile(code, str(DOC), "exec"), namespace)
    scenario, maze, plans = namespace["scenario"], namespace["maze"], namespace["plans"]
    assert plans.shape == (scenario.n_robots, 176, 2)
    np.testing.assert_array_equal(plans[:, 0], scenario.starts())
    np.testing.assert_array_equal(plans[:, -1], scenario.goals())
    assert maze.sdf(plans).min() > 0.0  # no state inside a wall
    # What the block prints is what its comment says.
    printed = capsys.readouterr().out.strip()
    expected = re.search(r"print\(.*\)  # (.*)", code)[1]
    assert printed == expected


def test_the_error_the_page_shows_for_a_start_in_the_wall(tutorial_dir):
    start = re.search(r"With `start: (\[[^\]]+\])`", DOC.read_text())[1]
    scenario_file = tutorial_dir / "my_scenario.yaml"
    text = scenario_file.read_text()
    scenario_file.write_text(re.sub(r"^start: \[[^\]]+\]", f"start: {start}", text, flags=re.M))
    scenario = load_scenario("my_scenario.yaml")
    shown = only("text", "ScenarioError").strip().removeprefix("ScenarioError: ")
    with pytest.raises(ScenarioError) as raised:
        scenario.validate(load_maze(scenario.maze))
    assert str(raised.value) == shown


def test_the_shipped_config_is_the_page_s_and_names_its_files():
    text = (ROOT / CONFIG).read_text()
    assert only("yaml", f"`{CONFIG}`") == text
    ops = yaml.safe_load(text)["ops"]
    scenario = yaml.safe_load(saved_files()["my_scenario.yaml"])
    assert ops["guided_plans"]["config"]["scenarios"] == ["my_scenario.yaml"]
    assert ops["single_agent_policy"]["config"]["env"]["maze"] == scenario["maze"]
    assert ops["diffusion_checkpoint"]["config"]["maze"] == scenario["maze"]
    command = only("bash", "dagster asset materialize")
    assert f"-m pipeline --select '*' -c {CONFIG}" in command


def test_the_readme_shows_the_tutorial_s_scenario_and_commands():
    readme = (ROOT / "README.md").read_text()
    scenarios = [body for lang, _, body in fenced_blocks(readme) if lang == "yaml"]
    assert len(scenarios) == 1
    assert yaml.safe_load(scenarios[0]) == yaml.safe_load(saved_files()["my_scenario.yaml"])
    assert "-m benchmarks.tools.interference_oracle --scenarios my_scenario.yaml" in readme
    assert f"-c {CONFIG}" in readme


@pytest.mark.parametrize("profiles", [[CONFIG], ["configs/smoke.yaml", CONFIG]])
def test_the_run_config_is_accepted_by_the_job(profiles):
    """The page's command and its quick try (two -c files, merged as the CLI merges them)."""
    import dagster as dg
    from dagster_shared.yaml_utils import load_yaml_from_glob_list

    from pipeline.definitions import defs

    assert all((ROOT / p).is_file() for p in profiles)  # the CLI skips a missing file
    run_config = load_yaml_from_glob_list([str(ROOT / p) for p in profiles])
    assert run_config["ops"]["guided_plans"]["config"]["scenarios"] == ["my_scenario.yaml"]
    dg.validate_run_config(defs.resolve_implicit_global_asset_job_def(), run_config)
