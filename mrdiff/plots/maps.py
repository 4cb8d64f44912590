"""Figures drawn over the maze: its walls, routes, plans, coverage and value fields."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from mrdiff.maze import Maze
from mrdiff.plots.canvas import ROUTE_COLOUR, WALL_COLOUR, figure

__all__ = [
    "draw_maze",
    "plot_maze_route",
    "plot_coverage",
    "plot_value_field",
    "plot_plans",
    "plot_joint_plans",
]


def draw_maze(ax: Axes, maze: Maze) -> None:
    """Draw the maze's walls (grey rectangles, gid "wall") and arena boundary (gid "arena")."""
    for x0, y0, x1, y1 in maze.walls:
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                facecolor=WALL_COLOUR,
                edgecolor="0.3",
                linewidth=0.8,
                gid="wall",
            )
        )
    ax0, ay0, ax1, ay1 = maze.arena
    ax.add_patch(
        Rectangle(
            (ax0, ay0),
            ax1 - ax0,
            ay1 - ay0,
            fill=False,
            edgecolor="0.15",
            linewidth=2.0,
            gid="arena",
        )
    )
    pad = 0.03 * max(ax1 - ax0, ay1 - ay0)
    ax.set_xlim(ax0 - pad, ax1 + pad)
    ax.set_ylim(ay0 - pad, ay1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_maze_route(
    maze: Maze,
    start: np.ndarray,
    goal: np.ndarray,
    path: str | Path | None = None,
    *,
    resolution: float = 0.25,
    clearance: float = 0.3,
    dpi: int = 110,
) -> Figure:
    """The maze with the geodesic route from start (star) to goal (circle).

    The title gives the route's geodesic length in metres. When `path` is given the figure
    is also saved there (format from the suffix).
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    fig = Figure(figsize=(7, 7), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_maze(ax, maze)
    field = maze.geodesic(goal, resolution=resolution, clearance=clearance)
    length = float(field.distance_at(start))
    if np.isfinite(length):
        line = np.vstack([start, field.route(start), goal])
        ax.plot(
            line[:, 0],
            line[:, 1],
            color=ROUTE_COLOUR,
            linewidth=2.0,
            gid="route",
            label="geodesic route",
        )
        title = f"{maze.name}: geodesic route {length:.1f} m"
    else:
        title = f"{maze.name}: no route from start to goal"
    ax.plot(
        *start,
        marker="*",
        markersize=16,
        color="tab:green",
        linestyle="none",
        gid="start",
        label="start",
    )
    ax.plot(
        *goal,
        marker="o",
        markersize=10,
        color="tab:red",
        linestyle="none",
        gid="goal",
        label="goal",
    )
    ax.set_title(title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=9, frameon=False)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=dpi)
    return fig


def plot_coverage(maze: Maze, x: np.ndarray, y: np.ndarray, *, cell: float = 0.5) -> Figure:
    """Heatmap of visited positions over the maze (log counts per cell), walls on top."""
    fig, ax = figure(size=(7, 6.2))
    x0, y0, x1, y1 = maze.arena
    bins = [np.arange(x0, x1 + cell, cell), np.arange(y0, y1 + cell, cell)]
    counts, _, _ = np.histogram2d(np.asarray(x), np.asarray(y), bins=bins)
    image = ax.imshow(
        np.log1p(counts.T),
        origin="lower",
        extent=(x0, x1, y0, y1),
        cmap="viridis",
        interpolation="nearest",
    )
    draw_maze(ax, maze)
    fig.colorbar(image, ax=ax, label="log(1 + states per cell)", shrink=0.85)
    ax.set_title(f"coverage of {len(np.asarray(x)):,} states")
    fig.tight_layout()
    return fig


def plot_value_field(
    x: np.ndarray,
    y: np.ndarray,
    value: np.ndarray,
    grad: np.ndarray,
    others: np.ndarray,
    *,
    title: str,
    slots: np.ndarray | None = None,
) -> Figure:
    """V over a robot's position (colour, value [len(y), len(x)]) with grad V as arrows.

    grad [len(y), len(x), 2]; others [k, 2] are the robots held fixed (black dots); slots,
    when given, marks the robot's formation place (a cross).
    """
    fig, ax = figure(size=(6.4, 5.6))
    image = ax.pcolormesh(x, y, value, cmap="viridis", shading="nearest")
    fig.colorbar(image, ax=ax, label="V(s)", shrink=0.85)
    norm = np.linalg.norm(grad, axis=-1, keepdims=True)
    unit = grad / np.maximum(norm, 1e-12)  # directions; the colour already shows the size
    ax.quiver(x, y, unit[..., 0], unit[..., 1], color="white", width=0.003, gid="grad")
    others = np.asarray(others)
    ax.plot(others[:, 0], others[:, 1], "o", color="black", markersize=8, label="other robots")
    if slots is not None:
        ax.plot(*np.asarray(slots), "x", color="tab:red", markersize=10, label="formation place")
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def plot_plans(
    maze: Maze, plans: np.ndarray, starts: np.ndarray, goals: np.ndarray, *, title: str
) -> Figure:
    """Trajectories [B, H, 2] over the maze, one colour each; stars at starts, circles at goals."""
    fig, ax = figure(size=(7, 7))
    draw_maze(ax, maze)
    colours = [f"C{i % 10}" for i in range(len(plans))]
    for plan, start, goal, colour in zip(plans, starts, goals, colours, strict=True):
        ax.plot(plan[:, 0], plan[:, 1], color=colour, linewidth=1.4, alpha=0.9)
        ax.plot(*start, marker="*", markersize=12, color=colour, linestyle="none")
        ax.plot(*goal, marker="o", markersize=8, color=colour, linestyle="none")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_joint_plans(maze: Maze, panels: dict, goals: np.ndarray, *, title: str) -> Figure:
    """Side-by-side joint plans: panels maps a title to positions [N, H, 2]; one colour per
    robot (the same in every panel), stars at starts, circles at goals [N, 2]."""
    fig = Figure(figsize=(6.2 * len(panels), 6.4), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (name, positions) in zip(axes, panels.items(), strict=True):
        draw_maze(ax, maze)
        for i, path in enumerate(np.asarray(positions)):
            colour = f"C{i % 10}"
            ax.plot(path[:, 0], path[:, 1], color=colour, linewidth=1.5, label=f"robot {i}")
            ax.plot(*path[0], marker="*", markersize=13, color=colour, linestyle="none")
            ax.plot(*goals[i], marker="o", markersize=8, color=colour, linestyle="none")
        ax.set_title(name)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig
