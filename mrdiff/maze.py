"""The maze: walls, signed distance, occupancy grid, geodesic distance, start/goal sampling.

A maze is an arena rectangle (its outer boundary walls are implied) plus axis-aligned box
walls. Every geometric fact downstream is computed here, once: the physics world builds its
wall boxes from `Maze.walls`, the lidar casts against them, R_obs and the clearance guide
use `Maze.sdf` / `Maze.sdf_torch`.

A maze file is YAML::

    name: my_maze
    arena: [xmin, ymin, xmax, ymax]     # metres
    wall_height: 0.5                    # optional, for the physics world
    walls:
      - [xmin, ymin, xmax, ymax]        # one axis-aligned box per line
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import torch
import yaml
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["Maze", "GeodesicField", "load_maze", "shipped_mazes", "MazeError"]

_SQRT2 = float(np.sqrt(2.0))


class MazeError(ValueError):
    """A maze definition is invalid; the message names the file and the problem."""


def shipped_definitions(folder: str) -> list[str]:
    """Names of the YAML definitions shipped in the package folder ``mrdiff/<folder>``."""
    root = resources.files("mrdiff") / folder
    return sorted(p.name.removesuffix(".yaml") for p in root.iterdir() if p.name.endswith(".yaml"))


def read_definition(
    name_or_path: str | Path,
    folder: str,
    *,
    kind: str,
    error: type[Exception],
    unknown: str | None = None,
) -> tuple[str, str]:
    """(text, source) of a shipped definition by name or of a YAML file by path.

    Shared by mazes and scenarios; `kind` names the thing in the messages of `error`, and
    `unknown` (default: kind) what an unknown name is called.
    """
    text_path = str(name_or_path)
    if text_path.endswith((".yaml", ".yml")) or "/" in text_path:
        path = Path(text_path)
        if not path.is_file():
            raise error(f"{kind} file not found: {path}")
        return path.read_text(), str(path)
    shipped = shipped_definitions(folder)
    if text_path not in shipped:
        raise error(
            f"unknown {unknown or kind} {text_path!r}; shipped {kind}s: {shipped}, "
            "or give the path of a .yaml file"
        )
    text = (resources.files("mrdiff") / folder / f"{text_path}.yaml").read_text()
    return text, f"shipped {kind} {text_path!r}"


def shipped_mazes() -> list[str]:
    """Names of the mazes shipped as package data."""
    return shipped_definitions("mazes")


def load_maze(name_or_path: str | Path) -> Maze:
    """Load a shipped maze by name (e.g. ``"paper"``) or a maze YAML file by path."""
    text, source = read_definition(
        name_or_path, "mazes", kind="maze", error=MazeError, unknown="maze name"
    )
    return Maze.from_yaml_text(text, source=source)


def _box_sdf_np(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact signed distance from points [..., 2] to boxes [B, 2]; returns [..., B]."""
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    q = np.abs(points[..., None, :] - centre) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(q.max(axis=-1), 0.0)
    return outside + inside


def _box_sdf_torch(points: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    q = (points[..., None, :] - centre).abs() - half
    squared = q.clamp(min=0.0).square().sum(-1)
    # sqrt has an infinite derivative at 0: take it only where the point is outside.
    positive = squared > 0
    outside = torch.where(positive, squared.where(positive, torch.ones_like(squared)).sqrt(), 0.0)
    inside = q.max(dim=-1).values.clamp(max=0.0)
    return outside + inside


@dataclass(frozen=True)
class Maze:
    """An arena [xmin, ymin, xmax, ymax] with axis-aligned box walls [W, 4] (metres)."""

    name: str
    arena: tuple[float, float, float, float]
    walls: np.ndarray
    wall_height: float = 0.5
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_yaml_text(cls, text: str, *, source: str = "<string>") -> Maze:
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise MazeError(f"{source}: not valid YAML ({exc})") from exc
        if not isinstance(raw, dict):
            raise MazeError(f"{source}: expected a mapping with keys name, arena, walls")
        unknown = set(raw) - {"name", "arena", "walls", "wall_height"}
        if unknown:
            raise MazeError(
                f"{source}: unknown keys {sorted(unknown)}; accepted: name, arena, walls, "
                "wall_height"
            )
        arena = _parse_box(raw.get("arena"), f"{source}: arena")
        walls_raw = raw.get("walls", [])
        if not isinstance(walls_raw, list):
            raise MazeError(f"{source}: walls must be a list of [xmin, ymin, xmax, ymax]")
        walls = np.array(
            [_parse_box(w, f"{source}: wall {i}") for i, w in enumerate(walls_raw)], dtype=float
        ).reshape(-1, 4)
        for i, (x0, y0, x1, y1) in enumerate(walls):
            if x0 < arena[0] or y0 < arena[1] or x1 > arena[2] or y1 > arena[3]:
                raise MazeError(
                    f"{source}: wall {i} [{x0}, {y0}, {x1}, {y1}] lies outside the arena {arena}"
                )
        height = raw.get("wall_height", 0.5)
        if not isinstance(height, (int, float)) or height <= 0:
            raise MazeError(f"{source}: wall_height must be a positive number, got {height!r}")
        maze = cls(str(raw.get("name", Path(source).stem)), arena, walls, float(height))
        if not (maze.occupancy(0.25) == 0).any():
            raise MazeError(f"{source}: the walls leave no free cell in the arena")
        return maze

    # --- geometry ---------------------------------------------------------------------

    @property
    def size(self) -> tuple[float, float]:
        return self.arena[2] - self.arena[0], self.arena[3] - self.arena[1]

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Signed distance [...] from points [..., 2] to the nearest wall surface.

        Positive in free space, negative inside a wall or outside the arena; exact outside
        the walls (the outer boundary counts as a wall).
        """
        points = np.asarray(points, dtype=float)
        x0, y0, x1, y1 = self.arena
        to_boundary = np.minimum.reduce(
            [points[..., 0] - x0, x1 - points[..., 0], points[..., 1] - y0, y1 - points[..., 1]]
        )
        if len(self.walls) == 0:
            return to_boundary
        to_walls = _box_sdf_np(points, self.walls[:, :2], self.walls[:, 2:]).min(axis=-1)
        return np.minimum(to_walls, to_boundary)

    def sdf_torch(self, points: torch.Tensor) -> torch.Tensor:
        """`sdf` as a torch function of points [..., 2], differentiable in the points."""
        x0, y0, x1, y1 = self.arena
        px, py = points[..., 0], points[..., 1]
        to_boundary = torch.stack([px - x0, x1 - px, py - y0, y1 - py]).min(dim=0).values
        if len(self.walls) == 0:
            return to_boundary
        walls = torch.as_tensor(self.walls, dtype=points.dtype, device=points.device)
        to_walls = _box_sdf_torch(points, walls[:, :2], walls[:, 2:]).min(dim=-1).values
        return torch.minimum(to_walls, to_boundary)

    def raycast(self, origins: np.ndarray, angles: np.ndarray, max_range: float) -> np.ndarray:
        """Distance along rays to the first wall surface, capped at max_range.

        origins [M, 2], angles [M, R] (world frame, radians) -> ranges [M, R]. Slab test
        against every wall box and the arena boundary.
        """
        direction = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # [M, R, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / direction
        o = origins[:, None, :]
        # Arena boundary: the ray leaves the arena at the nearest exit face.
        lo_a, hi_a = np.array(self.arena[:2]), np.array(self.arena[2:])
        exit_t = np.maximum((lo_a - o) * inv, (hi_a - o) * inv).min(axis=-1)
        best = np.minimum(exit_t, max_range)
        if len(self.walls):
            o, inv = o[..., None, :], inv[..., None, :]  # [M, R, 1, 2]
            t0 = (self.walls[:, :2] - o) * inv
            t1 = (self.walls[:, 2:] - o) * inv
            t_near = np.minimum(t0, t1).max(axis=-1)  # [M, R, W]
            t_far = np.maximum(t0, t1).min(axis=-1)
            hit = (t_far >= np.maximum(t_near, 0.0)) & np.isfinite(t_near)
            t_hit = np.where(hit, np.maximum(t_near, 0.0), np.inf).min(axis=-1)
            best = np.minimum(best, t_hit)
        return np.clip(best, 0.0, max_range)

    # --- grids ------------------------------------------------------------------------

    def grid_shape(self, resolution: float) -> tuple[int, int]:
        """(ny, nx) cells of the given size in metres covering the arena."""
        if resolution <= 0:
            raise ValueError(f"resolution must be positive, got {resolution}")
        w, h = self.size
        return int(np.ceil(h / resolution - 1e-9)), int(np.ceil(w / resolution - 1e-9))

    def cell_centres(self, resolution: float) -> np.ndarray:
        """Centres [ny, nx, 2] of the grid cells."""
        ny, nx = self.grid_shape(resolution)
        xs = self.arena[0] + (np.arange(nx) + 0.5) * resolution
        ys = self.arena[1] + (np.arange(ny) + 0.5) * resolution
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx, gy], axis=-1)

    def occupancy(self, resolution: float, clearance: float = 0.0) -> np.ndarray:
        """uint8 grid [ny, nx]: 1 where the cell centre is within `clearance` of a wall."""
        return (self.sdf(self.cell_centres(resolution)) <= clearance).astype(np.uint8)

    def cell_of(self, points: np.ndarray, resolution: float) -> np.ndarray:
        """Integer (row, col) [..., 2] of the cells holding points [..., 2], clipped."""
        ny, nx = self.grid_shape(resolution)
        col = np.floor((points[..., 0] - self.arena[0]) / resolution).astype(np.int64)
        row = np.floor((points[..., 1] - self.arena[1]) / resolution).astype(np.int64)
        return np.stack([np.clip(row, 0, ny - 1), np.clip(col, 0, nx - 1)], axis=-1)

    # --- geodesic distance ------------------------------------------------------------

    def geodesic(
        self, goal: np.ndarray, *, resolution: float = 0.25, clearance: float = 0.3
    ) -> GeodesicField:
        """Shortest-path distance field to `goal` through cells with `clearance` to walls.

        Fields are cached per (goal cell, resolution, clearance).
        """
        graph, free = self._graph(resolution, clearance)
        row, col = self.cell_of(np.asarray(goal, dtype=float), resolution)
        key = ("field", int(row), int(col), resolution, clearance)
        if key not in self._cache:
            goal_index = self._nearest_free_index(resolution, clearance)[row, col]
            dist, pred = dijkstra(graph, indices=goal_index, return_predecessors=True)
            self._cache[key] = GeodesicField(
                maze=self,
                goal_index=int(goal_index),
                resolution=resolution,
                distance=dist.reshape(free.shape),
                next_cell=np.where(pred < 0, np.arange(pred.size), pred),
                nearest_free=self._nearest_free_index(resolution, clearance),
            )
        return self._cache[key]

    def _graph(self, resolution: float, clearance: float) -> tuple[csr_matrix, np.ndarray]:
        """8-connected grid graph over free cells; diagonals only where both sides are free."""
        key = ("graph", resolution, clearance)
        if key not in self._cache:
            self._cache[key] = self._build_graph(resolution, clearance)
        return self._cache[key]

    def _build_graph(self, resolution: float, clearance: float) -> tuple[csr_matrix, np.ndarray]:
        free = self.occupancy(resolution, clearance) == 0
        ny, nx = free.shape
        index = np.arange(ny * nx).reshape(ny, nx)
        rows, cols, weights = [], [], []
        for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
            r0, r1 = max(0, -dr), ny - max(0, dr)
            c0, c1 = max(0, -dc), nx - max(0, dc)
            a = (slice(r0, r1), slice(c0, c1))
            b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
            ok = free[a] & free[b]
            if dr and dc:  # no corner cutting
                ok &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
            rows.append(index[a][ok])
            cols.append(index[b][ok])
            weights.append(np.full(ok.sum(), resolution * (_SQRT2 if dr and dc else 1.0)))
        r, c, w = map(np.concatenate, (rows, cols, weights))
        n = ny * nx
        graph = csr_matrix((np.r_[w, w], (np.r_[r, c], np.r_[c, r])), shape=(n, n))
        return graph, free

    def _nearest_free_index(self, resolution: float, clearance: float) -> np.ndarray:
        """Flat index [ny, nx] of the nearest free cell (itself where free)."""
        key = ("nearest", resolution, clearance)
        if key in self._cache:
            return self._cache[key]
        free = self._graph(resolution, clearance)[1]
        if not free.any():
            raise MazeError(
                f"maze {self.name!r} has no cell with clearance {clearance} m at resolution "
                f"{resolution} m"
            )
        _, (rr, cc) = ndimage.distance_transform_edt(~free, return_indices=True)
        self._cache[key] = rr * free.shape[1] + cc
        return self._cache[key]

    # --- sampling ---------------------------------------------------------------------

    def sample_free_points(
        self, n: int, rng: np.random.Generator, *, clearance: float
    ) -> np.ndarray:
        """n points [n, 2] uniform over the free space with sdf >= clearance."""
        out = np.empty((0, 2))
        lo, hi = np.array(self.arena[:2]), np.array(self.arena[2:])
        for _ in range(1000):
            cand = rng.uniform(lo, hi, size=(max(4 * n, 64), 2))
            out = np.concatenate([out, cand[self.sdf(cand) >= clearance]])
            if len(out) >= n:
                return out[:n]
        raise MazeError(f"maze {self.name!r}: no free point with clearance {clearance} m")

    def sample_start_goal(
        self,
        n: int,
        rng: np.random.Generator,
        *,
        clearance: float,
        min_route: float = 2.0,
        max_route: float = np.inf,
        goals: np.ndarray | None = None,
        resolution: float = 0.25,
    ) -> tuple[np.ndarray, np.ndarray]:
        """n start/goal pairs ([n, 2] each) with min_route <= geodesic length <= max_route.

        Goals are drawn from `goals` [G, 2] when given (a pool whose distance fields are
        cached), otherwise uniformly over the free space.
        """
        starts, chosen = np.empty((n, 2)), np.empty((n, 2))
        for i in range(n):
            for _attempt in range(200):
                goal = (
                    goals[rng.integers(len(goals))]
                    if goals is not None
                    else self.sample_free_points(1, rng, clearance=clearance)[0]
                )
                field = self.geodesic(goal, resolution=resolution, clearance=clearance)
                cand = self.sample_free_points(32, rng, clearance=clearance)
                route = field.distance_at(cand)
                ok = (route >= min_route) & (route <= max_route)
                if ok.any():
                    starts[i], chosen[i] = cand[np.flatnonzero(ok)[0]], goal
                    break
            else:
                raise MazeError(
                    f"maze {self.name!r}: no start/goal pair with a route in "
                    f"[{min_route}, {max_route}] m"
                )
        return starts, chosen


def _parse_box(value, where: str) -> tuple[float, float, float, float]:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 4
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise MazeError(f"{where} must be four numbers [xmin, ymin, xmax, ymax], got {value!r}")
    x0, y0, x1, y1 = map(float, value)
    if not (x1 > x0 and y1 > y0):
        raise MazeError(f"{where} is malformed: need xmin < xmax and ymin < ymax, got {value!r}")
    return x0, y0, x1, y1


@dataclass(frozen=True, eq=False)
class GeodesicField:
    """Grid shortest-path distances to one goal, with a look-ahead waypoint lookup.

    Points in blocked cells (too close to a wall) are read at the nearest free cell.
    """

    maze: Maze
    goal_index: int  # flat index of the goal cell
    resolution: float
    distance: np.ndarray  # [ny, nx], inf where unreachable
    next_cell: np.ndarray  # [ny*nx] flat index of the next cell towards the goal
    nearest_free: np.ndarray  # [ny, nx] flat index of the nearest free cell
    _lookahead: dict = field(default_factory=dict, repr=False)

    @property
    def goal(self) -> np.ndarray:
        """Centre [2] of the goal cell."""
        return self.cell_centre(np.array(self.goal_index))

    def flat_index(self, points: np.ndarray) -> np.ndarray:
        """Flat cell index [...] of points [..., 2], moved to the nearest free cell."""
        row, col = np.moveaxis(self.maze.cell_of(points, self.resolution), -1, 0)
        return self.nearest_free[row, col]

    def cell_centre(self, flat: np.ndarray) -> np.ndarray:
        """Centres [..., 2] of flat cell indices."""
        nx = self.distance.shape[1]
        xy = np.stack([flat % nx, flat // nx], -1) * self.resolution
        return xy + np.array(self.maze.arena[:2]) + self.resolution / 2

    def distance_at(self, points: np.ndarray) -> np.ndarray:
        """Geodesic distance [...] from points [..., 2] to the goal (metres)."""
        points = np.asarray(points, dtype=float)
        flat = self.flat_index(points)
        return self.interpolate(self.distance.ravel()[flat], points, flat)

    def interpolate(self, cell_distance: np.ndarray, points: np.ndarray, flat: np.ndarray):
        """Distances of points from those of their cells (`flat`): add the offset from each
        point to its cell centre, so that the distance falls smoothly inside a cell."""
        return cell_distance + np.linalg.norm(points - self.cell_centre(flat), axis=-1)

    def lookahead_table(self, lookahead: float) -> np.ndarray:
        """Flat index [n] of the cell about `lookahead` metres along the route from each cell.

        The goal cell points to itself, so the table stops there.
        """
        steps = max(1, int(round(lookahead / self.resolution)))
        if steps not in self._lookahead:
            table = np.arange(self.next_cell.size)
            for _ in range(steps):
                table = self.next_cell[table]
            self._lookahead[steps] = table
        return self._lookahead[steps]

    def waypoint(self, points: np.ndarray, lookahead: float) -> np.ndarray:
        """The point [..., 2] about `lookahead` metres further along the route (or the goal)."""
        flat = self.flat_index(np.asarray(points, dtype=float))
        return self.cell_centre(self.lookahead_table(lookahead)[flat])

    def route(self, start: np.ndarray, max_points: int = 10_000) -> np.ndarray:
        """Cell centres [K, 2] of the shortest route from start to the goal."""
        flat = int(self.flat_index(np.asarray(start, dtype=float)))
        cells = [flat]
        while self.next_cell[flat] != flat and len(cells) < max_points:
            flat = int(self.next_cell[flat])
            cells.append(flat)
        return self.cell_centre(np.array(cells))
