"""Figures of executed plans: planned against executed paths, and a top-down GIF of one run."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from PIL import Image

from mrdiff.maze import Maze
from mrdiff.plots.maps import draw_maze
from mrdiff.sim.car import ROBOT_RADIUS

__all__ = ["plot_planned_executed", "plot_planned_vs_executed", "execution_gif"]


def plot_planned_executed(maze: Maze, panels: dict, *, title: str) -> Figure:
    """One panel per entry of panels: name -> (planned [N, H, 2], executed [N, H, 2],
    contact [N, H] bool); planned dashed, executed solid, executed contacts as crosses."""
    fig = Figure(figsize=(6.2 * len(panels), 6.4), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (name, (planned, executed, contact)) in zip(axes, panels.items(), strict=True):
        draw_maze(ax, maze)
        for i in range(len(planned)):
            colour = f"C{i % 10}"
            ax.plot(*planned[i].T, color=colour, linewidth=1.0, linestyle="--", alpha=0.8)
            ax.plot(*executed[i].T, color=colour, linewidth=1.6, label=f"robot {i}")
            ax.plot(*planned[i, 0], marker="*", markersize=12, color=colour, linestyle="none")
            ax.plot(*planned[i, -1], marker="o", markersize=7, color=colour, linestyle="none")
            hit = executed[i][contact[i]]
            ax.plot(hit[:, 0], hit[:, 1], "x", color="k", markersize=5, linestyle="none")
        ax.set_title(f"{name}: planned dashed, executed solid, contacts x")
        ax.set_aspect("equal")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def execution_gif(
    maze: Maze,
    planned: np.ndarray,
    executed: np.ndarray,
    yaw: np.ndarray,
    contact: np.ndarray,
    *,
    dt: float,
    stride: int = 2,
    title: str = "",
) -> bytes:
    """An animated GIF (bytes) of one executed joint run seen from above: each car a disc of
    the robot radius with its heading, its plan's state at the same time as a ring, the
    executed trail behind it; a car drawn red-edged while it touches another car or a wall.
    planned, executed [N, H, 2], yaw [N, H], contact [N, H] bool; one frame every stride
    states, played at the simulation's speed (dt seconds a state)."""
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    n, horizon = executed.shape[:2]
    fig = Figure(figsize=(5.5, 5.5), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_maze(ax, maze)
    ax.set_aspect("equal")
    colours = [f"C{i % 10}" for i in range(n)]
    for i in range(n):
        ax.plot(*planned[i].T, color=colours[i], linewidth=0.6, linestyle="--", alpha=0.5)
    trails = [ax.plot([], [], color=colours[i], linewidth=1.2)[0] for i in range(n)]
    bodies = PatchCollection(
        [Circle((0, 0), ROBOT_RADIUS) for _ in range(n)], facecolors=colours, linewidths=1.5
    )
    rings = PatchCollection(
        [Circle((0, 0), ROBOT_RADIUS) for _ in range(n)],
        facecolors="none",
        edgecolors=colours,
        linestyles="dotted",
    )
    ax.add_collection(bodies)
    ax.add_collection(rings)
    headings = [ax.plot([], [], color="k", linewidth=1.0)[0] for _ in range(n)]
    label = ax.set_title("")
    frames = []
    for t in range(0, horizon, stride):
        bodies.set_paths([Circle(executed[i, t], ROBOT_RADIUS) for i in range(n)])
        rings.set_paths([Circle(planned[i, t], ROBOT_RADIUS) for i in range(n)])
        bodies.set_edgecolors(["red" if contact[i, t] else "black" for i in range(n)])
        for i in range(n):
            trails[i].set_data(executed[i, : t + 1, 0], executed[i, : t + 1, 1])
            tip = executed[i, t] + 2 * ROBOT_RADIUS * np.array(
                [np.cos(yaw[i, t]), np.sin(yaw[i, t])]
            )
            headings[i].set_data([executed[i, t, 0], tip[0]], [executed[i, t, 1], tip[1]])
        label.set_text(f"{title}  t = {t} ({t * dt:.1f} s)")
        canvas.draw()
        frames.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3]).quantize(64))
    buffer = io.BytesIO()
    frames[0].save(
        buffer,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=int(round(1000 * dt * stride)),
        loop=0,
    )
    return buffer.getvalue()


def plot_planned_vs_executed(summary, *, title: str) -> Figure:
    """Per method (rows of execution_summary for one scenario): R_agent and R_obs planned
    beside executed, and the executed contact and goal shares, mean with a std bar."""
    fig = Figure(figsize=(12, 4), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    methods = list(summary["method"])
    x = np.arange(len(methods))
    panels = (
        ("R_agent (%)", ("r_agent_planned", "planned"), ("r_agent", "executed")),
        ("R_obs (%)", ("r_obs_planned", "planned"), ("r_obs", "executed")),
        ("executed (%)", ("car_contact_pct", "car-car contact"), ("goal_reach_pct", "at goal")),
    )
    for ax, (label, *bars) in zip(axes, panels, strict=True):
        for i, (column, name) in enumerate(bars):
            ax.bar(
                x + (i - 0.5) * 0.4,
                summary[f"{column}_mean"],
                0.4,
                yerr=summary[f"{column}_std"].fillna(0.0),
                capsize=4,
                label=name,
            )
        ax.set_xticks(x, methods, rotation=15)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig
