"""One validity measure for single-robot plans, and the fixed trips it is measured on.

A plan is *wall-safe* when its body (radius 0.254 m) keeps clear of every wall box and of
the arena's edge at every state and along every step, each step swept as a straight segment.
The segment test is exact, not sampled: along a segment the signed distance to one box is a
convex function of the segment's parameter, so its minimum lies at one of a few critical
parameters (the segment's ends, the projections of the box's corners, the crossings of the
box's edge and centre lines, and of its inner diagonals), all of which are evaluated. The
distance to the arena's edge is a minimum of linear functions, so its minimum along a
segment lies at an end.

The shortest route a body can take (`body_route_length`) is the visibility-graph shortest
path around the walls inflated by the radius as squares: exact for square-cornered
inflations, at most (2 - pi/2) r ~ 0.11 m longer per corner than with rounded ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import dijkstra

from mrdiff.evaluation.stats import wilson_interval
from mrdiff.maze import Maze, MazeError
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = [
    "segment_clearance",
    "swept_clearance",
    "body_route_length",
    "check_free_point",
    "PairSetConfig",
    "pair_set",
    "plan_validity",
    "validity_summary",
    "share",
]

_CHUNK = 8192  # segments per vectorised block: [chunk, walls, 16, 2] floats stay ~20 MB


def _box_min_along(a: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact minimum over s in [0, 1] of each box's signed distance at a + s d.

    a, d [S, 2]; lo, hi [W, 2] -> [S, W]."""
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    a3, d3 = a[:, None, :], d[:, None, :]  # [S, 1, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        length2 = (d3**2).sum(-1)  # [S, 1]
        corners = np.stack(
            [lo, np.c_[lo[:, 0], hi[:, 1]], np.c_[hi[:, 0], lo[:, 1]], hi], axis=1
        )  # [W, 4, 2]
        project = ((corners[None] - a3[:, :, None]) * d3[:, :, None]).sum(-1) / length2[
            ..., None
        ]  # [S, W, 4]
        lines = np.stack([lo, centre, hi], axis=1)  # [W, 3, 2]: edge and centre lines
        cross = (lines[None] - a3[:, :, None]) / d3[:, :, None]  # [S, W, 3, 2]
        cross = cross.reshape(*cross.shape[:2], 6)
        # Inner diagonals: |u_x + s d_x| - h_x = |u_y + s d_y| - h_y for each sign pair.
        u = a3 - centre[None]  # [S, W, 2]
        diagonals = []
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                slope = sx * d3[..., 0] - sy * d3[..., 1]
                rhs = half[None, :, 0] - half[None, :, 1] - sx * u[..., 0] + sy * u[..., 1]
                diagonals.append(rhs / slope)
        ends = np.broadcast_to(np.array([0.0, 1.0]), (*project.shape[:2], 2))
        s = np.concatenate([ends, project, cross, np.stack(diagonals, -1)], axis=-1)
    s = np.clip(np.nan_to_num(s, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0)  # [S, W, 16]
    points = a3[:, :, None] + s[..., None] * d3[:, :, None]  # [S, W, 16, 2]
    q = np.abs(points - centre[None, :, None]) - half[None, :, None]
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return (outside + inside).min(axis=-1)


def segment_clearance(maze: Maze, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact minimum of `maze.sdf` along each segment from a to b ([..., 2] each) -> [...].

    Negative where the segment enters a wall or leaves the arena (its deepest point)."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    shape = a.shape[:-1]
    a, b = a.reshape(-1, 2), b.reshape(-1, 2)
    walls = np.full(len(a), np.inf)
    if len(maze.walls):
        lo, hi = maze.walls[:, :2], maze.walls[:, 2:]
        for k in range(0, len(a), _CHUNK):
            block = slice(k, k + _CHUNK)
            walls[block] = _box_min_along(a[block], b[block] - a[block], lo, hi).min(axis=-1)
    ends = np.minimum(maze.sdf(a), maze.sdf(b))  # the arena edge: its minimum is at an end
    return np.minimum(ends, walls).reshape(shape)


def swept_clearance(maze: Maze, positions: np.ndarray) -> np.ndarray:
    """Least `segment_clearance` [B] over the steps of plans [B, H, 2]: the body is clear of
    every wall along the whole plan when it is at least the radius."""
    return segment_clearance(maze, positions[:, :-1], positions[:, 1:]).min(axis=1)


def _route_nodes(maze: Maze, radius: float) -> np.ndarray:
    """Corners [M, 2] of the walls inflated by radius (squares) that a body can stand on."""
    margin = radius * (1 + 1e-6) + 1e-9
    lo, hi = maze.walls[:, :2] - margin, maze.walls[:, 2:] + margin
    corners = np.concatenate(
        [lo, np.c_[lo[:, 0], hi[:, 1]], np.c_[hi[:, 0], lo[:, 1]], hi]
    ).reshape(-1, 2)
    return corners[maze.sdf(corners) >= radius]


def body_route_length(
    maze: Maze, starts: np.ndarray, goals: np.ndarray, *, radius: float = ROBOT_RADIUS
) -> np.ndarray:
    """Length [B] of the shortest path from each start to its goal ([B, 2] each) that keeps a
    body of `radius` clear of every wall (inf where there is none)."""
    starts, goals = np.atleast_2d(starts).astype(float), np.atleast_2d(goals).astype(float)
    nodes = _route_nodes(maze, radius)
    m = len(nodes)
    key = ("route_graph", radius)
    if key not in maze._cache:  # node-to-node visibility, the same for every pair
        i, j = np.triu_indices(m, k=1)
        seen = segment_clearance(maze, nodes[i], nodes[j]) >= radius
        graph = np.zeros((m + 2, m + 2))
        graph[i[seen], j[seen]] = np.linalg.norm(nodes[i[seen]] - nodes[j[seen]], axis=-1)
        maze._cache[key] = graph + graph.T
    base = maze._cache[key]
    out = np.empty(len(starts))
    for k, (start, goal) in enumerate(zip(starts, goals, strict=True)):
        graph = base.copy()
        ends = np.stack([start, goal])
        to_nodes = np.linalg.norm(ends[:, None] - nodes[None], axis=-1)  # [2, M]
        seen = segment_clearance(maze, ends[:, None], nodes[None]) >= radius
        graph[m : m + 2, :m] = np.where(seen, to_nodes, 0.0)
        graph[:m, m : m + 2] = graph[m : m + 2, :m].T
        if segment_clearance(maze, start, goal) >= radius:
            graph[m, m + 1] = graph[m + 1, m] = np.linalg.norm(goal - start)
        out[k] = dijkstra(graph, indices=m)[m + 1]
    return out


def check_free_point(
    maze: Maze, point, *, what: str, clearance: float = ROBOT_RADIUS, error=MazeError
) -> None:
    """Refuse a start or goal a body cannot stand on: inside a wall, outside the arena or
    closer than `clearance` to either. The error (an `error`) names the point and its
    clearance."""
    point = np.asarray(point, dtype=float)
    if point.shape != (2,) or not np.isfinite(point).all():
        raise error(f"{what} must be a finite point [x, y], got {point.tolist()}")
    x0, y0, x1, y1 = maze.arena
    inside = x0 <= point[0] <= x1 and y0 <= point[1] <= y1
    distance = float(maze.sdf(point))
    if not inside:
        raise error(
            f"{what} {point.tolist()} lies outside the arena {list(maze.arena)} of maze "
            f"{maze.name!r}: its clearance is {distance:.3f} m"
        )
    if distance < clearance:
        where = "inside a wall" if distance < 0 else "too close to a wall"
        raise error(
            f"{what} {point.tolist()} is {where} of maze {maze.name!r}: its clearance is "
            f"{distance:.3f} m, a body needs at least {clearance:.3f} m"
        )


@dataclass(frozen=True)
class PairSetConfig:
    """A fixed set of start/goal trips, uniform in free space, drawn from its own seed."""

    n: int = 200
    """Trips in the set."""
    seed: int = 0
    """Seed of the draw; a test set's is written down before its first result."""
    clearance: float = 0.5
    """Least distance of every start and goal to a wall (m)."""
    min_route: float = 3.0
    """Shortest geodesic trip (m)."""
    max_route: float = 60.0
    """Longest geodesic trip (m)."""

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"a pair set needs n >= 1 trips, got {self.n}")
        if self.clearance < ROBOT_RADIUS:
            raise ValueError(
                f"clearance must be at least the body radius {ROBOT_RADIUS} m, got {self.clearance}"
            )
        if not 0 <= self.min_route < self.max_route:
            raise ValueError(
                f"need 0 <= min_route < max_route, got {self.min_route}, {self.max_route}"
            )


def pair_set(maze: Maze, config: PairSetConfig) -> tuple[np.ndarray, np.ndarray]:
    """The set's starts and goals ([n, 2] each): each goal uniform in free space, its start
    uniform among the free points whose geodesic route lies in [min_route, max_route]."""
    rng = np.random.default_rng(config.seed)
    return maze.sample_start_goal(
        config.n,
        rng,
        clearance=config.clearance,
        min_route=config.min_route,
        max_route=config.max_route,
    )


def plan_validity(
    positions: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    maze: Maze,
    *,
    radius: float = ROBOT_RADIUS,
    dynamics=None,
    route: np.ndarray | None = None,
    max_route_ratio: float | None = None,
) -> dict[str, np.ndarray]:
    """Per-plan validity of single-robot plans [B, H, 2] from starts to goals [B, 2].

    clearance_m: the least distance of the centre to a wall over every step swept as a
    segment; wall_safe: clearance_m >= radius; centre_in_wall: clearance_m < 0;
    penetration_m: how deep the body reaches into a wall (0 when wall-safe); route_m: the
    body's shortest route; route_ratio: path length over it; max_step_m. dynamics, when given,
    is a callable positions -> dict of per-plan arrays whose "within_limits" entry is a bool
    [B] (the car's measured limits); its entries are added, and `valid` requires it.
    route [B]: the trips' `body_route_length`, when already known (a sampler drawing again
    for the same trips). max_route_ratio, when given, is a bound `valid` also requires.
    """
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[-1] != 2 or positions.shape[1] < 2:
        raise ValueError(f"positions must be [B, H >= 2, 2], got {positions.shape}")
    if not np.isfinite(positions).all():
        raise ValueError("positions hold NaN or inf: a plan's validity is undefined")
    clearance = swept_clearance(maze, positions)
    steps = np.linalg.norm(np.diff(positions, axis=1), axis=-1)
    if route is None:
        route = body_route_length(maze, starts, goals, radius=radius)
    out = {
        "clearance_m": clearance,
        "wall_safe": clearance >= radius,
        "centre_in_wall": clearance < 0,
        "penetration_m": np.maximum(radius - clearance, 0.0),
        "route_m": route,
        "route_ratio": steps.sum(axis=1) / route,
        "max_step_m": steps.max(axis=1),
        "goal_error_m": np.linalg.norm(positions[:, -1] - goals, axis=-1),
    }
    valid = out["wall_safe"].copy()
    if max_route_ratio is not None:
        valid &= out["route_ratio"] <= max_route_ratio
    if dynamics is not None:
        measured = dynamics(positions)
        out.update(measured)
        valid &= np.asarray(measured["within_limits"], dtype=bool)
    out["valid"] = valid
    return out


def share(flags: np.ndarray, prefix: str) -> dict[str, float]:
    """{prefix}_share of True flags, with its 95 % Wilson interval (_low, _high) and _n."""
    k, n = int(np.sum(flags)), len(flags)
    if n == 0:
        return {f"{prefix}_share": float("nan"), f"{prefix}_n": 0.0}
    low, high = wilson_interval(k, n)
    return {
        f"{prefix}_share": k / n,
        f"{prefix}_low": low,
        f"{prefix}_high": high,
        f"{prefix}_n": float(n),
    }


def validity_summary(validity: dict[str, np.ndarray], *, long_trip: float = 30.0) -> dict:
    """Shares (with 95 % Wilson intervals) and extremes of `plan_validity`'s per-plan arrays;
    the trips of `long_trip` metres and more are also reported on their own."""
    long = validity["route_m"] >= long_trip
    ratio = validity["route_ratio"]
    out = {
        **share(validity["wall_safe"], "wall_safe"),
        **share(validity["wall_safe"][long], "wall_safe_long"),
        **share(~validity["centre_in_wall"], "centre_free"),
        **share(validity["valid"], "valid"),
        "deepest_penetration_m": float(validity["penetration_m"].max()),
        "route_ratio_median": float(np.median(ratio)),
        "route_ratio_max": float(ratio.max()),
        "max_step_m": float(validity["max_step_m"].max()),
    }
    if "within_limits" in validity:
        out.update(share(np.asarray(validity["within_limits"], bool), "within_limits"))
    return out
