"""The classical planner beside ours: multi-agent path finding on an occupancy grid (pymapf),
its plan then driven within the car's limits.

1. The maze becomes a grid of `cell`-metre cells; a cell is free when its centre keeps the
   body radius plus `margin` from every wall.
2. Each robot's start and goal go to the nearest free cell not taken by another robot, and
   a pymapf solver (`solver`: "lacam", "wcbs", "cbs", "pibt", "prioritized", "lns") finds
   paths free of vertex and edge conflicts, 4-connected unless `diagonals`.
3. Each path runs start -> its cells -> goal (with timing "order", straightened by
   `shortcut`s that stay near its cells), its corners cut `smoothing` times (Chaikin), and
   becomes a trajectory of the same horizon by `timing`:
   - "order" (default): each robot drives its path within the car's limits, passing each
     cell in the grid plan's order of visits (`mrdiff.coordination.dependency_timing`);
   - "accel": the paths re-timed in priority order, each robot kept apart from those before
     it (`retime_robots`, kind "accel"), the grid plan's timing as the target;
   - "raw": the grid plan's own clock, one grid step every (H - 1) / (T + 2) states for a
     makespan of T, straight between cells (stop-and-go at every step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pymapf

from mrdiff.bounds import NonNegative, NonNegativeInt, Positive
from mrdiff.coordination.dependency_timing import (
    drive_in_order,
    speed_caps,
    visit_dependencies,
)
from mrdiff.coordination.per_robot import JointPlan
from mrdiff.coordination.retiming import (
    RetimingConfig,
    arc_lengths,
    points_along,
    retime_robots,
)
from mrdiff.evaluation.metrics import pair_step_distances
from mrdiff.evaluation.success import SuccessCriterion, joint_success
from mrdiff.evaluation.validity import segment_clearance
from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = ["GridPlannerConfig", "GridPlanError", "plan_on_grid", "free_cells"]


TIMINGS = ("order", "accel", "raw")


class GridPlanError(ValueError):
    """The grid planner cannot be set up as configured; the message names the value."""


@dataclass(frozen=True)
class GridPlannerConfig:
    """How `plan_on_grid` plans."""

    solver: str = "lacam"
    """A pymapf solver name (`pymapf.available_solvers()`)."""
    cell: Positive = 0.75
    """Grid cell size (m): at least the separation over sqrt 2, so that two robots on a
    conflict-free grid plan, moving at once, stay apart."""
    margin: NonNegative = 0.15
    """Clearance a free cell's centre keeps beyond the body radius (m): room for smoothing."""
    diagonals: bool = False
    """8-connected moves instead of 4-connected."""
    shortcut: Positive | None = 0.55
    """With timing "order", the largest distance (m) a shortcut may stray from the robot's own
    cell-centre path: each run of waypoints that a straight segment can replace, the segment
    keeping the body plus `margin` off the walls and within this distance of the cells, is
    replaced (any-angle string pulling). A shortcut leaves the cells the grid plan kept
    apart: the robots of a pair that then comes closer than the separation drive their
    unshortened paths, then their unsmoothed ones, round after round, until no such pair is
    left. None: no shortcuts."""
    smoothing: NonNegativeInt = 3
    """Corner-cutting passes over each path: faster corners, but a cut corner also cuts the
    side-steps a grid plan makes to let another robot by."""
    corner_reach: Positive | None = 0.3
    """With timing "order", each corner-cutting pass cuts at most this far (m) from a corner;
    None (and the other timings): a quarter of each leg."""
    timing: str = "order"
    """How the grid plan becomes a trajectory: "order": each robot drives its smoothed path
    within the car's limits, passing each cell in the grid plan's order of visits
    (`mrdiff.coordination.dependency_timing`); "accel": each smoothed path re-timed in
    priority order within the car's limits (`retime_robots`); "raw": the grid plan's own
    timing, straight between cells (apart as the grid plan is, but stop-and-go at every
    grid step)."""
    retiming: RetimingConfig = field(
        default_factory=lambda: RetimingConfig(kind="accel", restarts=2, longest_first=True)
    )
    """The timing that makes the grid plan drivable."""
    criterion: SuccessCriterion = field(default_factory=SuccessCriterion)
    """What a joint plan must keep; its time limit is the solver's budget."""

    def __post_init__(self) -> None:
        if self.solver not in pymapf.available_solvers():
            raise GridPlanError(
                f"solver must be one of {pymapf.available_solvers()}, got {self.solver!r}"
            )
        if self.timing not in TIMINGS:
            raise GridPlanError(f"timing must be one of {TIMINGS}, got {self.timing!r}")
        if self.shortcut is not None and not self.shortcut >= 0:
            raise GridPlanError(f"shortcut must be None or >= 0 m, got {self.shortcut}")
        if self.corner_reach is not None and not self.corner_reach > 0:
            raise GridPlanError(f"corner_reach must be None or > 0 m, got {self.corner_reach}")
        if not self.cell > 0 or not self.margin >= 0 or self.smoothing < 0:
            raise GridPlanError(
                f"need cell > 0, margin >= 0 and smoothing >= 0, got {self.cell}, "
                f"{self.margin}, {self.smoothing}"
            )


def free_cells(maze: Maze, config: GridPlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    """bool [rows, cols] (True: free) and the cell centres [rows, cols, 2] (m)."""
    x0, y0, x1, y1 = maze.arena
    cols, rows = int((x1 - x0) // config.cell), int((y1 - y0) // config.cell)
    pad = np.array([(x1 - x0) - cols * config.cell, (y1 - y0) - rows * config.cell]) / 2
    cx = x0 + pad[0] + (np.arange(cols) + 0.5) * config.cell
    cy = y0 + pad[1] + (np.arange(rows) + 0.5) * config.cell
    centres = np.stack(np.meshgrid(cx, cy), axis=-1)  # [rows, cols, 2], row = y
    free = maze.sdf(centres.reshape(-1, 2)).reshape(rows, cols) >= ROBOT_RADIUS + config.margin
    return free, centres


def _assign(points: np.ndarray, free: np.ndarray, centres: np.ndarray, what: str) -> list:
    """The nearest free cell (row, col) of each point, each cell used once."""
    cells = np.argwhere(free)
    taken: set = set()
    out = []
    for robot, point in enumerate(points):
        order = np.argsort(np.linalg.norm(centres[free] - point, axis=-1))
        cell = next((tuple(cells[k]) for k in order if tuple(cells[k]) not in taken), None)
        if cell is None:
            raise GridPlanError(f"robot {robot}'s {what} {point.tolist()}: no free cell left")
        taken.add(cell)
        out.append((int(cell[0]), int(cell[1])))
    return out


def _chaikin(path: np.ndarray, passes: int, reach: float | None = None) -> np.ndarray:
    """path [K, 2] with its corners cut `passes` times (the ends kept): each corner replaced by
    the points a quarter of the way along its two legs, or at most `reach` (m) from it."""
    for _ in range(passes):
        if len(path) < 3:
            break
        a, b = path[:-1], path[1:]
        length = np.linalg.norm(b - a, axis=-1, keepdims=True)
        share = 0.25 if reach is None else np.minimum(0.25, reach / np.maximum(length, 1e-12))
        near_a, near_b = a + share * (b - a), b - share * (b - a)
        cut = np.stack([near_a, near_b], axis=1).reshape(-1, 2)
        path = np.concatenate([path[:1], cut[1:-1], path[-1:]])
    return path


def _densified(path: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline path [K, 2] with points added so that no segment is longer than
    `spacing`: the turn speed caps look half a segment around each point."""
    step = np.linalg.norm(np.diff(path, axis=0), axis=-1)
    pieces = [path[:1]]
    for a, b, length in zip(path[:-1], path[1:], step, strict=True):
        n = max(1, int(np.ceil(length / spacing)))
        pieces.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.concatenate(pieces)


def _projections(points: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each point [P, 2] and segment of the polyline path [K >= 2, 2]: how far along the
    segment its nearest point lies (m) and its distance to it, both [P, K - 1]."""
    start, d = path[:-1], np.diff(path, axis=0)
    length2 = np.maximum((d**2).sum(axis=-1), 1e-18)
    u = np.clip(((points[:, None] - start) * d).sum(axis=-1) / length2, 0.0, 1.0)
    distance = np.linalg.norm(start + u[..., None] * d - points[:, None], axis=-1)
    return u * np.sqrt(length2), distance


def _point_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """[P]: the distance of each point [P, 2] to the polyline path [K, 2]."""
    if len(path) < 2:
        return np.linalg.norm(points - path[0], axis=-1)
    return _projections(points, path)[1].min(axis=1)


def _stray(a: np.ndarray, b: np.ndarray, path: np.ndarray, spacing: float = 0.05) -> float:
    """The Hausdorff distance between the segment a -> b and the polyline path [K, 2]: how
    far either strays from the other (a polyline's farthest point from a segment is one of
    its vertices, distance to a segment being convex along each of its pieces)."""
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / spacing)) + 1)
    points = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    there = _point_to_polyline(points, path).max()
    back = _point_to_polyline(path, np.stack([a, b])).max()
    return float(max(there, back))


def shortcut_path(waypoints: np.ndarray, maze: Maze, clearance: float, stray: float) -> np.ndarray:
    """The waypoints [K, 2] with every run replaced by one straight segment where that
    segment keeps `clearance` from every wall (exact) and strays at most `stray` from the
    waypoints it replaces; from each kept waypoint, the farthest such one is next."""
    keep, i = [0], 0
    while i < len(waypoints) - 1:
        later = np.arange(i + 1, len(waypoints))
        clear = segment_clearance(maze, waypoints[i], waypoints[later]) >= clearance
        j = i + 1
        for k in later[::-1]:
            if (
                clear[k - i - 1]
                and _stray(waypoints[i], waypoints[k], waypoints[i : k + 1]) <= stray
            ):
                j = int(k)
                break
        keep.append(j)
        i = j
    return waypoints[keep]


def waypoint_arcs(path: np.ndarray, arc: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """[K]: the arc length along the smoothed path [H, 2] (arc lengths arc [H]) nearest each
    of its raw waypoints [K, 2], in order. Waypoint k is looked for no further along than the
    last one's plus the raw way between them: smoothing only shortens, and a path that
    comes back by a cell it left is not mistaken for its later pass."""
    raw = np.linalg.norm(np.diff(waypoints, axis=0), axis=-1)
    offsets, distances = _projections(waypoints, path)
    out = np.zeros(len(waypoints))
    out[-1] = arc[-1]
    for k in range(1, len(waypoints) - 1):
        along, near = arc[:-1] + offsets[k], distances[k].copy()
        window = (along >= out[k - 1] - 1e-9) & (along <= out[k - 1] + raw[k - 1] + 1e-9)
        near[~window] = np.inf
        out[k] = along[np.argmin(near)] if np.isfinite(near).any() else out[k - 1]
    return np.minimum(np.maximum.accumulate(out), arc[-1])


def _timed_along(waypoints: np.ndarray, smoothed: np.ndarray, horizon: int) -> np.ndarray:
    """[H, 2]: the smoothed path driven so that the share of it covered at each state is the
    share of the raw waypoints' [T + 3, 2] arc covered at their even timing."""
    raw = arc_lengths(waypoints)
    ticks = np.linspace(0, horizon - 1, len(waypoints))
    covered = np.interp(np.arange(horizon), ticks, raw) / max(raw[-1], 1e-12)
    arc = arc_lengths(smoothed)
    return points_along(smoothed, arc, covered * arc[-1])


def plan_on_grid(
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    horizon: int,
    config: GridPlannerConfig = GridPlannerConfig(),
) -> JointPlan:
    """A joint plan [N, H, 2] for robots from starts to goals [N, 2], or positions None when
    the solver found none within the time limit."""
    begin = time.perf_counter()
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    free, centres = free_cells(maze, config)
    start_cells = _assign(starts, free, centres, "start")
    goal_cells = _assign(goals, free, centres, "goal")
    agents = [
        pymapf.Agent(f"r{i}", start=s, goal=g)
        for i, (s, g) in enumerate(zip(start_cells, goal_cells, strict=True))
    ]
    grid = pymapf.GridMap((~free).astype(int).tolist())
    problem = pymapf.MAPFProblem(grid, agents, allow_diagonals=config.diagonals)
    limit = config.criterion.time_limit
    kwargs = {} if config.solver == "pibt" else {"time_limit": limit}
    solution = pymapf.solve(problem, config.solver, **kwargs)
    if solution is None:
        seconds = time.perf_counter() - begin
        verdict = {"success": False, "failure": "time", "seconds": seconds}
        return JointPlan(positions=None, seconds=seconds, rounds=1, verdict=verdict)
    rounds = 1
    if config.timing == "order":
        # Each robot's path, from the most direct to the grid plan's own: shortcut and
        # smoothed, smoothed, the cell centres.
        level = np.full(len(starts), 0 if config.shortcut is not None else 1)
        while True:
            plans = _driven_in_order(solution, starts, goals, centres, maze, horizon, config, level)
            close = _robots_too_close(plans, config.criterion.separation) & (level < 2)
            if not close.any():
                break
            level[close] += 1
            rounds += 1
    else:
        plans = _on_grid_clock(solution, starts, goals, centres, horizon, config)
        if config.timing == "accel":
            plans, _ = retime_robots(plans, config.retiming)
    seconds = time.perf_counter() - begin
    verdict = joint_success(plans, goals, maze, seconds=seconds, criterion=config.criterion)
    return JointPlan(positions=plans, seconds=seconds, rounds=rounds, verdict=verdict)


def _robots_too_close(plans: np.ndarray, separation: float) -> np.ndarray:
    """bool [N]: the robots of every pair closer than `separation` at a state or a step."""
    close = np.zeros(len(plans), dtype=bool)
    if len(plans) >= 2:
        pairs, distances = pair_step_distances(plans)
        close[pairs[(distances < separation).any(axis=1)].ravel()] = True
    return close


def _waypoints(cells: list, start, goal, centres) -> np.ndarray:
    """Start, the distinct cells' centres in order, goal: [K + 2, 2]."""
    distinct = [cells[0]] + [c for a, c in zip(cells, cells[1:], strict=False) if c != a]
    return np.concatenate([start[None], [centres[r, c] for r, c in distinct], goal[None]])


def _on_grid_clock(solution, starts, goals, centres, horizon, config) -> np.ndarray:
    """[N, H, 2]: each robot's (smoothed) path at the grid plan's clock, one grid step every
    (H - 1) / (T + 2) states for a makespan of T."""
    makespan = solution.makespan
    plans = np.empty((len(starts), horizon, 2))
    for i in range(len(starts)):
        cells = list(solution.paths[f"r{i}"])
        cells += [cells[-1]] * (makespan + 1 - len(cells))
        grid = np.array([centres[r, c] for r, c in cells])
        waypoints = np.concatenate([starts[i : i + 1], grid, goals[i : i + 1]])
        if config.timing == "raw":
            plans[i] = _timed_along(waypoints, waypoints, horizon)
        else:
            moving = np.r_[True, np.linalg.norm(np.diff(waypoints, axis=0), axis=1) > 0]
            smoothed = _chaikin(waypoints[moving], config.smoothing)
            plans[i] = _timed_along(waypoints, smoothed, horizon)
    return plans


def _driven_in_order(
    solution, starts, goals, centres, maze, horizon, config, level: np.ndarray
) -> np.ndarray:
    """[N, H, 2]: each robot on its path at its level [N] (0: shortcut and smoothed, 1:
    smoothed, 2: the cell centres), driven in the grid plan's order of visits."""
    cells = [list(solution.paths[f"r{i}"]) for i in range(len(starts))]
    paths, arcs, caps = [], [], []
    for i, robot_cells in enumerate(cells):
        waypoints = _waypoints(robot_cells, starts[i], goals[i], centres)
        path = waypoints
        if level[i] == 0:
            clearance = ROBOT_RADIUS + config.margin
            path = shortcut_path(waypoints, maze, clearance, config.shortcut)
        if level[i] < 2:
            path = _chaikin(path, config.smoothing, config.corner_reach)
        path = _densified(path, 0.1)
        arc = arc_lengths(path)
        arcs.append(waypoint_arcs(path, arc, waypoints))
        caps.append(speed_caps(path, arc, config.retiming))
        paths.append((path, arc))
    s = drive_in_order(
        arcs,
        caps,
        visit_dependencies(cells),
        horizon=horizon,
        accel=config.retiming.planned_accel,
        dt=config.retiming.control_period,
    )
    return np.stack([points_along(path, arc, s[i]) for i, (path, arc) in enumerate(paths)])
