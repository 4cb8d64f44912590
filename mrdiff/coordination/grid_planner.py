"""The classical planner beside ours: multi-agent path finding on an occupancy grid (pymapf),
its plan then driven within the car's limits.

1. The maze becomes a grid of `cell`-metre cells; a cell is free when its centre keeps the
   body radius plus `margin` from every wall.
2. Each robot's start and goal go to the nearest free cell not taken by another robot, and
   a pymapf solver (`solver`: "lacam", "wcbs", "cbs", "pibt", "prioritized", "lns") finds
   paths free of vertex and edge conflicts, 4-connected unless `diagonals`.
3. Each path runs start -> its cells -> goal, its corners cut `smoothing` times (Chaikin),
   and becomes a trajectory of the same horizon by `timing`:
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

from mrdiff.coordination.accel_timing import turn_speed_cap
from mrdiff.coordination.dependency_timing import drive_in_order, visit_dependencies
from mrdiff.coordination.per_robot import JointPlan
from mrdiff.coordination.retiming import (
    RetimingConfig,
    arc_lengths,
    points_along,
    retime_robots,
)
from mrdiff.evaluation.success import SuccessCriterion, joint_success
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
    cell: float = 0.75
    """Grid cell size (m): at least the separation over sqrt 2, so that two robots on a
    conflict-free grid plan, moving at once, stay apart."""
    margin: float = 0.15
    """Clearance a free cell's centre keeps beyond the body radius (m): room for smoothing."""
    diagonals: bool = False
    """8-connected moves instead of 4-connected."""
    smoothing: int = 0
    """Corner-cutting passes over each path: faster corners, but a cut corner also cuts the
    side-steps a grid plan makes to let another robot by."""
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


def _chaikin(path: np.ndarray, passes: int) -> np.ndarray:
    """path [K, 2] with its corners cut `passes` times (the ends kept)."""
    for _ in range(passes):
        if len(path) < 3:
            break
        a, b = path[:-1], path[1:]
        cut = np.stack([0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b], axis=1).reshape(-1, 2)
        path = np.concatenate([path[:1], cut[1:-1], path[-1:]])
    return path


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
    if config.timing == "order":
        plans = _driven_in_order(solution, starts, goals, centres, horizon, config)
    else:
        plans = _on_grid_clock(solution, starts, goals, centres, horizon, config)
        if config.timing == "accel":
            plans, _ = retime_robots(plans, config.retiming)
    seconds = time.perf_counter() - begin
    verdict = joint_success(plans, goals, maze, seconds=seconds, criterion=config.criterion)
    return JointPlan(positions=plans, seconds=seconds, rounds=1, verdict=verdict)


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


def _driven_in_order(solution, starts, goals, centres, horizon, config) -> np.ndarray:
    """[N, H, 2]: each robot on its smoothed path, driven in the grid plan's order of visits."""
    dt = config.retiming.control_period
    quantum = 0.02
    top = int(config.retiming.limits.top_speed * dt / quantum)
    lateral = config.retiming.planned_lateral * dt**2
    cells = [list(solution.paths[f"r{i}"]) for i in range(len(starts))]
    paths, arcs, caps = [], [], []
    for i, robot_cells in enumerate(cells):
        waypoints = _waypoints(robot_cells, starts[i], goals[i], centres)
        path = _chaikin(waypoints, config.smoothing)
        arc, raw = arc_lengths(path), arc_lengths(waypoints)
        arcs.append(raw / max(raw[-1], 1e-12) * arc[-1])  # each waypoint's share of the way
        along = np.arange(0.0, arc[-1] + quantum, quantum)
        cap = turn_speed_cap(path, arc, along, quantum, top, lateral) * quantum / dt
        caps.append(np.stack([along, np.maximum(cap, quantum / dt)]))
        paths.append((path, arc))
    s = drive_in_order(
        arcs,
        caps,
        visit_dependencies(cells),
        horizon=horizon,
        accel=config.retiming.planned_accel,
        dt=dt,
    )
    return np.stack([points_along(path, arc, s[i]) for i, (path, arc) in enumerate(paths)])
