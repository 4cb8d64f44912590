"""Problem sets: many per-robot problems (each robot its own start and goal) drawn in any maze.

Kinds, each a list of `Scenario`s drawn from one seed:
- random: every start and goal uniform in the free space, with a body's route
  (`mrdiff.evaluation.validity.body_route_length`) of min_route to max_route metres from each
  robot's start to its goal;
- swap: two groups of N/2 exchange places: group A starts around one point and ends around
  another, group B the other way; the two points are `swap_route` apart along the maze's
  route, so the groups meet head-on on the corridors between;
- crossing: two streams of N/2 cross: stream A runs from around one point to around another,
  through a crossing point, and stream B through the same point at an angle of at least
  `crossing_angle` degrees to A.
Every start and goal keeps `clearance` from the walls and `min_gap` from every other start
and goal (the robot's own included), so a robot parked at its goal never stands on another's
start.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from mrdiff.evaluation.validity import body_route_length
from mrdiff.maze import Maze
from mrdiff.scenarios.scenario import Scenario

__all__ = [
    "ProblemKind",
    "PROBLEM_KINDS",
    "ProblemSetConfig",
    "ProblemError",
    "problem_set",
    "split_sets",
]

ProblemKind = Literal["random", "swap", "crossing"]
PROBLEM_KINDS: tuple[str, ...] = get_args(ProblemKind)
_TRIES = 400


class ProblemError(ValueError):
    """A problem set cannot be drawn as configured; the message names the set and the value."""


@dataclass(frozen=True)
class ProblemSetConfig:
    """One problem set: `count` problems of `n_robots` robots of one kind, from `seed`."""

    kind: ProblemKind
    n_robots: int
    count: int
    seed: int
    maze: str = "paper"
    clearance: float = 0.5
    """Least distance of every start and goal to a wall (m)."""
    min_gap: float = 1.0
    """Least distance between any two starts and goals of a problem (m)."""
    min_route: float = 3.0
    """random: the shortest start-to-goal route a robot may get (m)."""
    max_route: float = 60.0
    """random: the longest start-to-goal route a robot may get (m)."""
    swap_route: tuple[float, float] = (15.0, 35.0)
    """swap: the range of route lengths between the two groups' centres (m)."""
    crossing_reach: tuple[float, float] = (6.0, 14.0)
    """crossing: the range of route lengths from the crossing point to each stream's end (m)."""
    crossing_angle: float = 60.0
    """crossing: the least angle between the two streams at the crossing point (degrees)."""

    def __post_init__(self) -> None:
        if self.kind not in PROBLEM_KINDS:
            raise ProblemError(f"problem kind must be one of {PROBLEM_KINDS}, got {self.kind!r}")
        if self.n_robots < 2 or (self.kind != "random" and self.n_robots % 2):
            raise ProblemError(
                f"{self.kind} problems need an even n_robots >= 2 (random: any >= 2), got "
                f"{self.n_robots}"
            )
        if self.count < 1:
            raise ProblemError(f"count must be >= 1, got {self.count}")
        for name in ("clearance", "min_gap"):
            if not getattr(self, name) > 0:
                raise ProblemError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("swap_route", "crossing_reach"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ProblemError(f"{name} must be (low, high) with 0 < low <= high, got "
                                   f"{getattr(self, name)}")  # fmt: skip
        if not 0 <= self.min_route <= self.max_route:
            raise ProblemError(
                f"need 0 <= min_route <= max_route, got {self.min_route}, {self.max_route}"
            )

    @property
    def name(self) -> str:
        return f"{self.kind}{self.n_robots}"


def problem_set(config: ProblemSetConfig, maze: Maze) -> list[Scenario]:
    """The set's problems, named {kind}{N}-{index}; each is validated against the maze."""
    rng = np.random.default_rng(config.seed)
    draw = {"random": _random, "swap": _swap, "crossing": _crossing}[config.kind]
    problems = []
    for index in range(config.count):
        starts, goals = draw(config, maze, rng)
        scenario = Scenario(
            name=f"{config.name}-{index}",
            maze=config.maze,
            robots=tuple(
                (tuple(map(float, s)), tuple(map(float, g)))
                for s, g in zip(starts, goals, strict=True)
            ),
        )
        scenario.validate(maze)
        problems.append(scenario)
    return problems


def split_sets(split: dict, *, maze: str = "paper") -> list[ProblemSetConfig]:
    """A split's sets, as configs/problems.yaml writes one: `seed`, `count`, `kinds` and
    `sizes` (every kind at every size), and optional `extra` sets ({kind, n_robots, count}).
    Each set's seed is derived from (split seed, kind, size), so a set is the same whichever
    other sets the split holds."""
    unknown = set(split) - {"seed", "count", "kinds", "sizes", "extra"}
    if unknown:
        raise ProblemError(
            f"a split takes seed, count, kinds, sizes and extra; unknown: {sorted(unknown)}"
        )
    entries = [
        {"kind": kind, "n_robots": n, "count": split["count"]}
        for kind in split.get("kinds", [])
        for n in split.get("sizes", [])
    ] + list(split.get("extra", []))
    sets = []
    for entry in entries:
        if entry["kind"] not in PROBLEM_KINDS:
            raise ProblemError(f"problem kind must be one of {PROBLEM_KINDS}, got {entry!r}")
        kind_index = PROBLEM_KINDS.index(entry["kind"])
        sequence = np.random.SeedSequence([split["seed"], kind_index, entry["n_robots"]])
        sets.append(ProblemSetConfig(**entry, seed=int(sequence.generate_state(1)[0]), maze=maze))
    return sets


def _free_near(
    maze: Maze, rng, centre, radius: float, n: int, taken: np.ndarray, config: ProblemSetConfig
) -> np.ndarray | None:
    """n free points within `radius` of centre, min_gap from each other and from `taken`
    (greedily, in the order drawn); None when they do not fit."""
    candidates = np.asarray(centre) + rng.uniform(-radius, radius, (_TRIES * n, 2))
    inside = np.linalg.norm(candidates - centre, axis=-1) <= radius
    candidates = candidates[inside & (maze.sdf(candidates) >= config.clearance)]
    chosen = np.empty((0, 2)) if taken is None else np.asarray(taken).reshape(-1, 2)
    start = len(chosen)
    for point in candidates:
        if len(chosen) - start == n:
            break
        if len(chosen) and np.linalg.norm(chosen - point, axis=-1).min() < config.min_gap:
            continue
        chosen = np.concatenate([chosen, point[None]])
    return chosen[start:] if len(chosen) - start == n else None


def _group(maze, rng, centre, n, taken, config):
    """n points around centre, the disc growing until they fit (None if 10 m do not)."""
    for radius in np.arange(1.0, 10.01, 0.5):
        points = _free_near(maze, rng, centre, radius, n, taken, config)
        if points is not None:
            return points
    return None


def _random(config: ProblemSetConfig, maze: Maze, rng) -> tuple[np.ndarray, np.ndarray]:
    starts, goals = [], []
    for _ in range(_TRIES * config.n_robots):
        if len(starts) == config.n_robots:
            break
        start, goal = maze.sample_free_points(2, rng, clearance=config.clearance)
        placed = np.array(starts + goals).reshape(-1, 2)
        gaps = np.linalg.norm(placed[None] - np.stack([start, goal])[:, None], axis=-1)
        if len(placed) and gaps.min() < config.min_gap:
            continue
        route = body_route_length(maze, start, goal)[0]
        if config.min_route <= route <= config.max_route:
            starts.append(start)
            goals.append(goal)
    if len(starts) < config.n_robots:
        raise ProblemError(
            f"{config.name}: could not place {config.n_robots} robots {config.min_gap} m apart "
            f"in maze {config.maze!r}; lower n_robots or min_gap"
        )
    return np.array(starts), np.array(goals)


def _swap(config: ProblemSetConfig, maze: Maze, rng) -> tuple[np.ndarray, np.ndarray]:
    half = config.n_robots // 2
    low, high = config.swap_route
    for _ in range(_TRIES):
        a, b = maze.sample_free_points(2, rng, clearance=config.clearance + 1.0)
        if not low <= body_route_length(maze, a, b)[0] <= high:
            continue
        group_a = _group(maze, rng, a, 2 * half, np.empty((0, 2)), config)
        group_b = None if group_a is None else _group(maze, rng, b, 2 * half, group_a, config)
        if group_b is not None:
            # Group A starts at a's first half and ends at b's first half; B the other way.
            starts = np.concatenate([group_a[:half], group_b[half:]])
            goals = np.concatenate([group_b[:half], group_a[half:]])
            return starts, goals
    raise ProblemError(
        f"{config.name}: found no two places {low}-{high} m apart by route with room for "
        f"{config.n_robots} robots in maze {config.maze!r}; change swap_route or n_robots"
    )


def _heading_in(maze: Maze, point: np.ndarray, towards: np.ndarray) -> np.ndarray:
    """Unit direction in which the route from `point` arrives at `towards`."""
    route = maze.geodesic(towards).route(point)
    back = route[max(0, len(route) - 7)]
    direction = np.asarray(towards) - back
    return direction / max(np.linalg.norm(direction), 1e-9)


def _crossing(config: ProblemSetConfig, maze: Maze, rng) -> tuple[np.ndarray, np.ndarray]:
    half = config.n_robots // 2
    low, high = config.crossing_reach
    cos_limit = np.cos(np.radians(config.crossing_angle))
    for _ in range(_TRIES):
        centre = maze.sample_free_points(1, rng, clearance=config.clearance + 1.0)[0]
        field = maze.geodesic(centre)
        ends = maze.sample_free_points(256, rng, clearance=config.clearance + 1.0)
        reach = field.distance_at(ends)
        ends = ends[(reach >= low) & (reach <= high)]
        if len(ends) < 4:
            continue
        heading = np.array([_heading_in(maze, e, centre) for e in ends[:48]])
        # Stream ends on opposite sides of the centre (headings in at the centre opposed).
        pairs = [
            (i, j)
            for i in range(len(heading))
            for j in range(i + 1, len(heading))
            if heading[i] @ heading[j] < -0.8
        ]
        rng.shuffle(pairs)
        for i, j in pairs[:64]:
            crossing = [
                (k, m)
                for k, m in pairs
                if len({i, j, k, m}) == 4 and abs(heading[i] @ heading[k]) <= cos_limit
            ]
            if not crossing:
                continue
            k, m = crossing[0]
            points = np.empty((0, 2))
            groups = []
            for end in (ends[i], ends[j], ends[k], ends[m]):
                group = _group(maze, rng, end, half, points, config)
                if group is None:
                    break
                groups.append(group)
                points = np.concatenate([points, group])
            if len(groups) == 4:
                return (
                    np.concatenate([groups[0], groups[2]]),
                    np.concatenate([groups[1], groups[3]]),
                )
    raise ProblemError(
        f"{config.name}: found no crossing point with two streams {low}-{high} m long at "
        f"{config.crossing_angle} degrees in maze {config.maze!r}; change crossing_reach"
    )
