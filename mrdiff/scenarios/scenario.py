"""A scenario: N robots in a maze, each with its own start and goal, or a formation (the
paper's form, a shorthand that expands to per-robot starts and goals). Shipped scenarios are
YAML files of this package; a scenario file of the user's is loaded by its path."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mrdiff.evaluation.validity import check_free_point
from mrdiff.maze import Maze, read_definition, shipped_definitions
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = [
    "Scenario",
    "ScenarioError",
    "TEST_SCENARIOS",
    "load_scenario",
    "scenario_from_dict",
    "shipped_scenarios",
]

TEST_SCENARIOS = ("paper", "team8", "team16")
"""The shipped scenarios results are reported on; guidance is never chosen on them (their
validation variants are `convoy`, `convoy8` and `convoy16`, with `ring`)."""


class ScenarioError(ValueError):
    """A scenario is invalid; the message names the scenario, the robot and the point."""


@dataclass(frozen=True)
class Scenario:
    """N robots, each with its own start and goal (`robots`), or as a formation: robot i goes
    from start + offsets[i] to goal + offsets[i] (the paper's form, a shorthand)."""

    name: str
    start: tuple[float, float] | None = None
    """Formation: the group centroid at the start (m)."""
    goal: tuple[float, float] | None = None
    """Formation: the group centroid at the goal (m)."""
    offsets: tuple[tuple[float, float], ...] | None = None
    """Formation: each robot's place relative to the centroid, the same at start and goal (m)."""
    maze: str = "paper"
    """Shipped maze name or path of a maze YAML file."""
    robots: tuple[tuple[tuple[float, float], tuple[float, float]], ...] | None = None
    """Per-robot problems: each robot's (start, goal) (m); None for a formation."""

    def __post_init__(self) -> None:
        formation = (self.start, self.goal, self.offsets)
        if self.robots is None and any(part is None for part in formation):
            raise ScenarioError(
                f"scenario {self.name!r}: give robots (each its start and goal) or a formation "
                f"(start, goal and offsets)"
            )
        if self.robots is not None and any(part is not None for part in formation):
            raise ScenarioError(
                f"scenario {self.name!r}: give robots or a formation (start, goal, offsets), "
                "not both"
            )

    def definition(self) -> dict:
        """The scenario as a plain dict of the fields its form uses (a formation's has no
        `robots`, so its cache key does not depend on the per-robot form)."""
        unused = ("robots",) if self.is_formation else ("start", "goal", "offsets")
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in unused}

    @property
    def is_formation(self) -> bool:
        """Whether the robots keep places around a shared target (what the MAPPO critic
        values); False for per-robot problems."""
        return self.robots is None

    @property
    def n_robots(self) -> int:
        return len(self.offsets) if self.is_formation else len(self.robots)

    def starts(self) -> np.ndarray:
        if not self.is_formation:
            return np.array([start for start, _ in self.robots], dtype=float).reshape(-1, 2)
        return np.asarray(self.start, dtype=float) + np.asarray(self.offsets, dtype=float)

    def goals(self) -> np.ndarray:
        if not self.is_formation:
            return np.array([goal for _, goal in self.robots], dtype=float).reshape(-1, 2)
        return np.asarray(self.goal, dtype=float) + np.asarray(self.offsets, dtype=float)

    def group_goal(self) -> np.ndarray:
        """The formation's goal, or the centroid of the robots' goals."""
        return np.asarray(self.goal, dtype=float) if self.is_formation else self.goals().mean(0)

    def validate(self, maze: Maze) -> None:
        """Every start and goal lies in the arena with at least one robot radius of clearance
        to the walls, and two radii (rho_agent: bodies apart) from every other robot's start
        or goal of the same kind."""
        if self.n_robots < 2:
            raise ScenarioError(
                f"scenario {self.name!r}: needs at least 2 robots, got {self.n_robots}"
            )
        for kind, points in (("start", self.starts()), ("goal", self.goals())):
            for robot, point in enumerate(points):
                what = f"scenario {self.name!r}: robot {robot}'s {kind}"
                check_free_point(maze, point, what=what, error=ScenarioError)
            gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)
            gaps[np.diag_indices(len(points))] = np.inf
            i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
            if gaps[i, j] < 2 * ROBOT_RADIUS:
                i, j = sorted((int(i), int(j)))
                raise ScenarioError(
                    f"scenario {self.name!r}: robot {i}'s {kind} {points[i].tolist()} is "
                    f"{gaps[i, j]:.3f} m from robot {j}'s {points[j].tolist()}; bodies need "
                    f"{2 * ROBOT_RADIUS} m"
                )


def shipped_scenarios() -> list[str]:
    return shipped_definitions("scenarios")


def _pair(value, where: str) -> tuple[float, float]:
    ok = isinstance(value, list | tuple) and len(value) == 2
    if not ok or not all(isinstance(v, int | float) for v in value):
        raise ScenarioError(f"{where} must be [x, y] in metres, got {value!r}")
    return float(value[0]), float(value[1])


def _robot(value, where: str) -> tuple[tuple[float, float], tuple[float, float]]:
    if not isinstance(value, dict) or set(value) != {"start", "goal"}:
        raise ScenarioError(
            f"{where} must be a mapping {{start: [x, y], goal: [x, y]}}, got {value!r}"
        )
    return _pair(value["start"], f"{where}: start"), _pair(value["goal"], f"{where}: goal")


def scenario_from_dict(raw: dict, *, source: str = "<dict>") -> Scenario:
    """A scenario of either form: `robots: [{start: [x, y], goal: [x, y]}, ...]`, or the
    formation `start`, `goal`, `offsets`; both may name their `name` and `maze`."""
    keys = {"name", "maze", "start", "goal", "offsets", "robots"}
    formation = {"start", "goal", "offsets"}
    ok = isinstance(raw, dict) and not set(raw) - keys
    given = set(raw) & formation if ok else set()
    if not ok or (given if "robots" in raw else given != formation):
        raise ScenarioError(
            f"{source}: a scenario is a mapping with robots (a list of {{start, goal}}) or with "
            f"start, goal, offsets (a formation), and name, maze; got {raw!r}"
        )
    name, maze = str(raw.get("name", Path(source).stem)), str(raw.get("maze", "paper"))
    if "robots" in raw:
        robots = raw["robots"]
        if not isinstance(robots, list) or not robots:
            raise ScenarioError(
                f"{source}: robots must be a list of {{start, goal}}, got {robots!r}"
            )
        entries = tuple(_robot(r, f"{source}: robot {i}") for i, r in enumerate(robots))
        return Scenario(name=name, maze=maze, robots=entries)
    offsets = raw["offsets"]
    if not isinstance(offsets, list) or not offsets:
        raise ScenarioError(f"{source}: offsets must be a list of [x, y], got {offsets!r}")
    return Scenario(
        name=name,
        start=_pair(raw["start"], f"{source}: start"),
        goal=_pair(raw["goal"], f"{source}: goal"),
        offsets=tuple(_pair(o, f"{source}: offset {i}") for i, o in enumerate(offsets)),
        maze=maze,
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (``"paper"``, ``"ring"``) or a scenario YAML file by path."""
    text, source = read_definition(name_or_path, "scenarios", kind="scenario", error=ScenarioError)
    return scenario_from_dict(yaml.safe_load(text), source=source)
