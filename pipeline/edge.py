"""Config validation at the edge: a bad value fails as one line, before any compute.

Every stage's Dagster ``Config`` derives from ``EdgeConfig``. Its fields declare what they
accept (``Literal`` choices, which Dagster checks before a run is even launched, and
pydantic bounds such as ``ge=0``, checked when the step builds its config); a value out of
bounds raises ``ConfigFieldError`` naming the op, the field, the value and what is accepted.
Checks that need more than one field or a file (a maze name, a horizon against the U-Net)
go through the helpers below, which name the field the same way.
"""

import hashlib
import json
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import dagster as dg
import pydantic

from mrdiff.maze import Maze, MazeError, load_maze, shipped_mazes
from mrdiff.planning.planner import check_scenarios
from mrdiff.scenarios.scenario import Scenario, ScenarioError, load_scenario

T = TypeVar("T")


class ConfigFieldError(ValueError):
    """A config value that is not accepted; the message names op, field and what is accepted."""


def field_error(op: str, field: str, value: Any, accepted: str) -> ConfigFieldError:
    return ConfigFieldError(f"{op}.config.{field} = {value!r} is not accepted: {accepted}")


class EdgeConfig(dg.Config):
    """A stage config whose out-of-bounds values fail as one ``ConfigFieldError`` line."""

    OP: ClassVar[str] = ""
    """The op (asset or check) this config belongs to, as it is named in run-config YAML."""

    def __init__(self, **data: Any):
        try:
            super().__init__(**data)
        except pydantic.ValidationError as exc:
            first = exc.errors()[0]
            field = ".".join(str(part) for part in first["loc"]) or "(config)"
            more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
            message = first["msg"][0].lower() + first["msg"][1:]
            raise field_error(self.OP, field, first.get("input"), message + more) from None

    def library(self, build: Callable[[], T]) -> T:
        """``build()`` (the mrdiff config); its ValueError becomes this op's config error."""
        try:
            return build()
        except ValueError as exc:
            raise ConfigFieldError(f"{self.OP}.config: {exc}") from None

    def checked_maze(self, field: str) -> Maze:
        """The maze that ``field`` (a dotted path: ``env.maze``) names, a shipped name or a
        YAML path, loaded before compute."""
        value: Any = self
        for part in field.split("."):
            value = getattr(value, part)
        try:
            return load_maze(value)
        except MazeError as exc:
            raise field_error(self.OP, field, value, str(exc)) from None


def maze_digest(maze: Maze) -> str:
    """sha256 of a maze's geometry (arena and walls), for cache keys."""
    text = json.dumps({"arena": list(maze.arena), "walls": maze.walls.tolist()})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def maze_file_digest(field: str, value: str, maze: Maze) -> dict[str, str]:
    """``{"<field>_digest": ...}`` when ``value`` is a maze file, whose content can change
    under the same path; ``{}`` for a shipped name, which changes only with the code (and
    so keeps the cache keys of the shipped mazes as they were)."""
    return {} if value in shipped_mazes() else {f"{field}_digest": maze_digest(maze)}


def upstream_metadata(context: dg.AssetExecutionContext, asset: str, key: str) -> Any:
    """A value of the latest materialisation's metadata of ``asset``, or None."""
    event = context.instance.get_latest_materialization_event(dg.AssetKey(asset))
    if event is None or event.asset_materialization is None:
        return None
    entry = event.asset_materialization.metadata.get(key)
    return None if entry is None else entry.value


def checked_scenarios(
    entries: list[str], *, op: str, field: str = "scenarios", methods: tuple[str, ...] = ()
) -> tuple[list[Scenario], dict[str, Maze]]:
    """The scenarios and their mazes, each start and goal checked free and `methods` checked
    to fit each, before any compute; a bad entry is reported as ``op``'s config ``field``."""
    scenarios, mazes = [], {}
    for entry in entries:
        try:
            scenario = load_scenario(entry)
            (maze,) = check_scenarios([scenario], methods).values()  # one entry at a time
        except (ScenarioError, MazeError) as exc:
            raise field_error(op, field, entry, str(exc)) from None
        if scenario.name in mazes:
            names = [s.name for s in scenarios]
            accepted = f"scenario names must be distinct; {scenario.name!r} is already {names}"
            raise field_error(op, field, entry, accepted)
        scenarios.append(scenario)
        mazes[scenario.name] = maze
    return scenarios, mazes
