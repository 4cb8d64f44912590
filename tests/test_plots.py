"""Maze figures: the expected artists are there, and they save as PNG."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from mrdiff.maze import Maze, load_maze
from mrdiff.plots.charts import plot_rates, plot_success_by_team, plot_sweep
from mrdiff.plots.maps import draw_maze, plot_joint_plans, plot_maze_route

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def paper() -> Maze:
    return load_maze("paper")


def _patches(ax, gid: str) -> list:
    return [p for p in ax.patches if p.get_gid() == gid]


def _line(ax, gid: str):
    lines = [line for line in ax.get_lines() if line.get_gid() == gid]
    assert len(lines) == 1
    return lines[0]


def test_draw_maze_walls_boundary_and_aspect(paper):
    fig = Figure()
    ax = fig.add_subplot()
    draw_maze(ax, paper)
    walls = _patches(ax, "wall")
    assert len(walls) == len(paper.walls)
    assert len(ax.patches) == len(paper.walls) + 1  # plus the arena boundary
    for patch, (x0, y0, x1, y1) in zip(walls, paper.walls, strict=True):
        assert isinstance(patch, Rectangle) and patch.get_fill()
        assert patch.get_xy() == pytest.approx((x0, y0))
        assert patch.get_width() == pytest.approx(x1 - x0)
        assert patch.get_height() == pytest.approx(y1 - y0)
        r, g, b, _ = patch.get_facecolor()
        assert r == g == b and 0.2 < r < 0.9  # grey
    (arena,) = _patches(ax, "arena")
    assert not arena.get_fill()
    assert arena.get_xy() == pytest.approx((-15.0, -15.0))
    assert (arena.get_width(), arena.get_height()) == pytest.approx((30.0, 30.0))
    assert ax.get_aspect() == 1.0
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < -15 < 15 < x1 and y0 < -15 < 15 < y1


def test_draw_maze_without_walls():
    empty = Maze.from_yaml_text("name: empty\narena: [0, 0, 4, 2]\n")
    fig = Figure()
    ax = fig.add_subplot()
    draw_maze(ax, empty)
    assert _patches(ax, "wall") == []
    assert len(_patches(ax, "arena")) == 1


def test_plot_maze_route_artists_and_png(paper, tmp_path):
    start, goal = np.array([-11.0, -11.0]), np.array([11.0, 11.0])
    out = tmp_path / "route.png"
    fig = plot_maze_route(paper, start, goal, path=out)
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    assert len(_patches(ax, "wall")) == len(paper.walls)
    route = _line(ax, "route")
    xy = np.asarray(route.get_xydata())
    assert np.linalg.norm(xy[0] - start) < 0.2 and np.linalg.norm(xy[-1] - goal) < 0.2
    # The route is the geodesic one: it keeps its clearance from every wall.
    assert (paper.sdf(xy[1:-1]) > 0.3).all()
    assert _line(ax, "start").get_marker() == "*"
    np.testing.assert_allclose(_line(ax, "start").get_xydata()[0], start)
    assert _line(ax, "goal").get_marker() == "o"
    np.testing.assert_allclose(_line(ax, "goal").get_xydata()[0], goal)
    # The title gives the route length in metres.
    length = float(paper.geodesic(goal).distance_at(start))
    assert f"{length:.1f} m" in ax.get_title()
    assert out.read_bytes()[:8] == PNG_MAGIC
    # The figure also saves on its own.
    again = tmp_path / "again.png"
    fig.savefig(again)
    assert again.stat().st_size > 1000 and again.read_bytes()[:8] == PNG_MAGIC


def test_plot_maze_route_without_a_route(tmp_path):
    split = Maze.from_yaml_text("name: split\narena: [0, 0, 10, 10]\nwalls:\n  - [4, 0, 6, 10]\n")
    fig = plot_maze_route(split, (2.0, 5.0), (8.0, 5.0))
    (ax,) = fig.axes
    assert [line for line in ax.get_lines() if line.get_gid() == "route"] == []
    assert "no route" in ax.get_title()
    fig.savefig(tmp_path / "split.png")
    assert (tmp_path / "split.png").read_bytes()[:8] == PNG_MAGIC


def test_joint_plans_side_by_side_one_colour_per_robot(paper):
    plans = np.cumsum(np.ones((3, 5, 2)), axis=1) + np.arange(3)[:, None, None]
    goals = plans[:, -1]
    fig = plot_joint_plans(paper, {"baseline": plans, "guided": plans + 0.5}, goals, title="t")
    left, right = fig.axes
    assert [ax.get_title() for ax in fig.axes] == ["baseline", "guided"]
    for ax in (left, right):
        paths = [line for line in ax.get_lines() if line.get_label().startswith("robot")]
        assert len(paths) == 3
    colours = [line.get_color() for line in left.get_lines() if line.get_label() == "robot 1"]
    assert colours == [
        line.get_color() for line in right.get_lines() if line.get_label() == "robot 1"
    ]


def test_rates_bars_carry_the_means():
    import pandas as pd

    summary = pd.DataFrame(
        {
            "method": ["baseline", "guided"],
            "r_agent_mean": [55.4, 41.8],
            "r_agent_std": [3.0, 2.0],
            "r_obs_mean": [4.6, 7.6],
            "r_obs_std": [1.0, float("nan")],
        }
    )
    fig = plot_rates(summary, title="paper")
    heights = [[round(p.get_height(), 1) for p in ax.patches] for ax in fig.axes[:2]]
    assert heights == [[55.4, 41.8], [4.6, 7.6]]


def test_sweep_curves_carry_the_means_and_mark_the_choice():
    import pandas as pd

    summary = pd.DataFrame(
        {
            "guidance_scale": [0.0, 10.0, 100.0],
            "r_agent_mean": [5.0, 3.0, 0.0],
            "r_agent_std": [1.0, 1.0, float("nan")],
            "r_obs_mean": [2.0, 4.0, 6.0],
            "r_obs_std": [0.5, 0.5, 0.5],
        }
    )
    fig = plot_sweep(summary, chosen=10.0, title="ring")
    for ax, means in zip(fig.axes[:2], ([5.0, 3.0, 0.0], [2.0, 4.0, 6.0]), strict=True):
        curve, chosen = ax.lines[0], ax.lines[-1]
        assert list(curve.get_ydata()) == means
        assert list(chosen.get_xdata()) == [10.0, 10.0]
        assert ax.get_xlim()[0] == pytest.approx(-5.0)  # half the smallest lambda swept


def test_success_lines_carry_the_rates_at_every_team_size():
    import pandas as pd

    from mrdiff.evaluation.stats import wilson_interval

    rows = []
    for method, hits in (("baseline", (0, 0, 0)), ("best", (10, 9, 10))):
        for n, k in zip((4, 8, 16), hits, strict=True):
            low, high = wilson_interval(k, 10)
            rows.append((method, n, k / 10, low, high))
    summary = pd.DataFrame(
        rows, columns=["method", "n_robots", "success", "success_low", "success_high"]
    )
    fig = plot_success_by_team(summary, title="success")
    lines = {c.get_label(): c.lines[0] for c in fig.axes[0].containers}
    assert set(lines) == {"baseline", "best"}
    assert list(lines["best"].get_xdata()) == [4, 8, 16]
    assert list(lines["best"].get_ydata()) == pytest.approx([100.0, 90.0, 100.0])
    assert list(lines["baseline"].get_ydata()) == [0.0, 0.0, 0.0]
    # Another share by its columns: the best method's bars end at its Wilson interval.
    strict = summary.rename(
        columns={"success": "strict", "success_low": "low", "success_high": "high"}
    )
    fig = plot_success_by_team(strict, title="strict", columns=("strict", "low", "high"))
    (best,) = [c for c in fig.axes[0].containers if c.get_label() == "best"]
    low, high = wilson_interval(9, 10)
    segment = best.lines[2][0].get_segments()[1]  # the error bar at 8 robots
    assert segment[:, 1] == pytest.approx([100 * low, 100 * high])
