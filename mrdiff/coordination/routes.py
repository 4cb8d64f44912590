"""The maze's shortest body route as a robot's path, where the model gives none that is safe.

The model's samples for one start and goal hardly depend on the noise (draws differ by
centimetres), so a trip whose sample enters a wall does so on every draw, and from 32
robots nearly every problem has such a trip. `route_path` gives that robot the geodesic
route through cells at `clearance` from every wall, smoothed, and spread evenly over the
horizon (the timing then sets its speed); a route whose body comes nearer a wall than the
radius at some step, or which does not exist, is None.
"""

from __future__ import annotations

import numpy as np

from mrdiff.coordination.retiming import arc_lengths, points_along
from mrdiff.evaluation.oracle import shortest_route
from mrdiff.evaluation.validity import swept_clearance
from mrdiff.maze import Maze
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = ["ROUTE_CLEARANCES", "route_path"]

ROUTE_CLEARANCES = (0.45, 0.35)
"""Cell clearances (m) tried in order: the wider keeps a margin where smoothing cuts a corner,
the narrower passes a doorway the wider closes."""
ROUTE_SMOOTHING = 5
"""Grid cells of the route's moving average."""


def route_path(
    maze: Maze,
    start: np.ndarray,
    goal: np.ndarray,
    horizon: int,
    *,
    clearances: tuple[float, ...] = ROUTE_CLEARANCES,
    radius: float = ROBOT_RADIUS,
) -> np.ndarray | None:
    """[horizon, 2]: the shortest route from start exactly to goal at the first of
    `clearances` whose route keeps the body (`radius`) off every wall along every step,
    evenly spaced in arc length; None when no clearance gives one."""
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    for clearance in clearances:
        try:
            route = shortest_route(maze, start, goal, clearance=clearance, smooth=ROUTE_SMOOTHING)
        except ValueError:  # no route through cells that clear
            continue
        arc = arc_lengths(route)
        path = points_along(route, arc, np.linspace(0.0, arc[-1], horizon))
        if swept_clearance(maze, path[None])[0] >= radius:
            return path
    return None
