"""Maze geometry against hand computations: sdf, raycast, occupancy, geodesics, file errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mrdiff.maze import Maze, MazeError, load_maze, shipped_mazes

# A 10 m x 10 m arena with one 2 m x 2 m box in the middle.
BOX_YAML = """
name: box
arena: [0, 0, 10, 10]
walls:
  - [4, 4, 6, 6]
"""

# A wall from the bottom boundary up to y = 8: left and right halves meet only over its top.
DETOUR_YAML = """
name: detour
arena: [0, 0, 10, 10]
walls:
  - [4, 0, 6, 8]
"""

# A full-height wall: the two halves never meet.
SPLIT_YAML = """
name: split
arena: [0, 0, 10, 10]
walls:
  - [4, 0, 6, 10]
"""

RES, CLEAR = 0.25, 0.3


@pytest.fixture(scope="module")
def box() -> Maze:
    return Maze.from_yaml_text(BOX_YAML)


@pytest.fixture(scope="module")
def detour() -> Maze:
    return Maze.from_yaml_text(DETOUR_YAML)


@pytest.fixture(scope="module")
def paper() -> Maze:
    return load_maze("paper")


# --- signed distance ----------------------------------------------------------------------

SDF_CASES = [
    # outside the box, nearest feature a face (the arena boundary is further)
    ((3.0, 5.0), 1.0),
    ((5.0, 7.0), 1.0),
    ((6.5, 4.8), 0.5),
    ((5.2, 3.25), 0.75),
    # outside the box, nearest feature a corner: distance to the corner
    ((7.0, 7.0), math.hypot(1.0, 1.0)),
    ((6.3, 6.4), 0.5),  # hypot(0.3, 0.4)
    ((3.4, 3.2), 1.0),  # hypot(0.6, 0.8) to the corner (4, 4)
    # inside the box: minus the distance to the nearest face
    ((5.0, 5.0), -1.0),
    ((4.5, 5.0), -0.5),
    ((5.0, 5.8), -0.2),
    ((4.1, 5.95), -0.05),
    # on a face and on a corner
    ((4.0, 5.0), 0.0),
    ((6.0, 6.0), 0.0),
    # near the arena boundary (which counts as a wall), and outside the arena
    ((0.5, 5.0), 0.5),
    ((9.9, 9.8), 0.1),
    ((2.0, 0.05), 0.05),
    ((-1.0, 5.0), -1.0),
    ((5.0, 10.5), -0.5),
]


def test_sdf_matches_hand_values(box):
    points = np.array([p for p, _ in SDF_CASES])
    expected = np.array([d for _, d in SDF_CASES])
    np.testing.assert_allclose(box.sdf(points), expected, atol=1e-12)


def test_sdf_keeps_leading_shape(box):
    grid = np.zeros((3, 4, 2)) + [3.0, 5.0]
    assert box.sdf(grid).shape == (3, 4)
    assert box.sdf(np.array([3.0, 5.0])).shape == ()


def test_sdf_without_walls_is_distance_to_boundary():
    empty = Maze.from_yaml_text("arena: [0, 0, 10, 4]\n")
    assert empty.walls.shape == (0, 4)
    np.testing.assert_allclose(empty.sdf(np.array([[1.0, 2.0], [9.5, 1.0]])), [1.0, 0.5])
    torch.testing.assert_close(
        empty.sdf_torch(torch.tensor([[1.0, 2.0], [9.5, 1.0]], dtype=torch.float64)),
        torch.tensor([1.0, 0.5], dtype=torch.float64),
    )


def test_sdf_torch_agrees_with_numpy(box, paper):
    rng = np.random.default_rng(0)
    for maze in (box, paper):
        lo, hi = np.array(maze.arena[:2]) - 1.0, np.array(maze.arena[2:]) + 1.0
        points = rng.uniform(lo, hi, size=(500, 2))
        expected = maze.sdf(points)
        got64 = maze.sdf_torch(torch.tensor(points, dtype=torch.float64)).numpy()
        np.testing.assert_allclose(got64, expected, atol=1e-12)
        got32 = maze.sdf_torch(torch.tensor(points, dtype=torch.float32))
        assert got32.dtype == torch.float32
        np.testing.assert_allclose(got32.numpy(), expected, atol=1e-5)
    hand = np.array([p for p, _ in SDF_CASES])
    np.testing.assert_allclose(
        box.sdf_torch(torch.tensor(hand, dtype=torch.float64)).numpy(), box.sdf(hand), atol=1e-12
    )


def _grad(maze: Maze, points: np.ndarray) -> np.ndarray:
    x = torch.tensor(points, dtype=torch.float64, requires_grad=True)
    maze.sdf_torch(x).sum().backward()
    return x.grad.numpy()


def test_sdf_torch_gradient_matches_finite_differences(box):
    # Away from kinks: a unique nearest feature at each point.
    points = np.array(
        [[3.0, 5.0], [5.0, 7.0], [7.0, 7.0], [6.3, 6.4], [3.4, 3.2], [4.5, 5.2], [5.3, 5.9],
         [1.0, 8.0], [9.2, 2.5]]
    )  # fmt: skip
    grad = _grad(box, points)
    h = 1e-6
    fd = np.stack(
        [(box.sdf(points + h * e) - box.sdf(points - h * e)) / (2 * h) for e in np.eye(2)], -1
    )
    np.testing.assert_allclose(grad, fd, atol=1e-6)
    # Hand values: unit outward normal of the nearest feature.
    np.testing.assert_allclose(grad[0], [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(grad[3], [0.6, 0.8], atol=1e-12)
    np.testing.assert_allclose(grad[7], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=-1), 1.0, atol=1e-9)


def test_sdf_torch_gradient_finite_on_faces_corners_and_inside(box):
    points = np.array([[4.0, 5.0], [5.0, 6.0], [4.0, 4.0], [6.0, 6.0], [5.0, 5.3], [4.5, 4.8]])
    grad = _grad(box, points)
    assert np.isfinite(grad).all()
    # On the left face the sdf falls moving into the box.
    np.testing.assert_allclose(grad[0], [-1.0, 0.0])
    # Inside, the nearest face is the top one (y = 6) for (5, 5.3) and the left one for
    # (4.5, 4.8): the gradient points out through it.
    np.testing.assert_allclose(grad[4], [0.0, 1.0])
    np.testing.assert_allclose(grad[5], [-1.0, 0.0])
    # float32 batch too: no NaN anywhere.
    x = torch.tensor(points, dtype=torch.float32, requires_grad=True)
    box.sdf_torch(x).sum().backward()
    assert torch.isfinite(x.grad).all()


# --- raycast ------------------------------------------------------------------------------


def test_raycast_hand_ranges(box):
    origins = np.array([[2.0, 5.0], [2.0, 2.0], [2.0, 7.0], [9.0, 9.0], [1.0, 5.0]])
    angles = np.array(
        [
            [0.0, np.pi, np.pi / 2, -np.pi / 2],  # to the box face, to three boundary faces
            [np.pi / 4, 0.0, np.pi / 2, 5 * np.pi / 4],  # into the corner (4, 4); ...
            [0.0, -np.pi / 2, np.pi, np.pi / 4],  # over the box; down; left; diagonal
            [np.pi / 4, 0.0, np.pi / 2, -3 * np.pi / 4],  # into the arena's corner; ...
            [math.atan2(0.5, 3.0), math.atan2(-0.9, 3.0), 0.0, math.atan2(0.95, 3.0)],
        ]
    )
    expected = np.array(
        [
            [2.0, 2.0, 5.0, 5.0],
            [2 * math.sqrt(2), 8.0, 8.0, 2 * math.sqrt(2)],
            [8.0, 7.0, 2.0, 3 * math.sqrt(2)],
            [math.sqrt(2), 1.0, 1.0, 3 * math.sqrt(2)],  # the last one hits the corner (6, 6)
            [math.hypot(3.0, 0.5), math.hypot(3.0, 0.9), 3.0, math.hypot(3.0, 0.95)],
        ]
    )
    np.testing.assert_allclose(box.raycast(origins, angles, max_range=20.0), expected, atol=1e-9)


def test_raycast_caps_at_max_range(box):
    origins = np.array([[2.0, 5.0]])
    angles = np.array([[0.0, np.pi / 2, np.pi, 3.0]])
    np.testing.assert_allclose(box.raycast(origins, angles, max_range=1.5), [[1.5] * 4])
    np.testing.assert_allclose(
        box.raycast(origins, angles[:, :3], max_range=4.0), [[2.0, 4.0, 2.0]]
    )


def test_raycast_just_inside_and_outside_a_face_and_from_inside(box):
    # Rays along x just above and just below the box's bottom face (y = 4).
    r = box.raycast(np.array([[1.0, 4.01], [1.0, 3.99]]), np.array([[0.0], [0.0]]), 20.0)
    np.testing.assert_allclose(r, [[3.0], [9.0]])
    # Origins inside a wall or on its face read zero.
    r = box.raycast(np.array([[5.0, 5.0], [4.0, 5.0]]), np.array([[0.3], [0.0]]), 20.0)
    np.testing.assert_allclose(r, [[0.0], [0.0]])


# --- occupancy ----------------------------------------------------------------------------


def test_occupancy_grid_shape_and_cells(box):
    occ = box.occupancy(1.0)
    assert occ.shape == (10, 10) and occ.dtype == np.uint8
    # Cells [4, 5] x [4, 5] (centres 4.5, 5.5) are inside the box; nothing else is.
    assert occ.sum() == 4
    assert occ[4, 4] == occ[4, 5] == occ[5, 4] == occ[5, 5] == 1
    assert occ[0, 0] == 0
    # Cell (row 5, col 2) has centre (2.5, 5.5): 1.5 m from the box, 2.5 m from the boundary.
    np.testing.assert_allclose(box.cell_centres(1.0)[5, 2], [2.5, 5.5])
    assert box.occupancy(1.0, clearance=1.4)[5, 2] == 0
    assert box.occupancy(1.0, clearance=1.5)[5, 2] == 1
    # The corner cell's centre (0.5, 0.5) is 0.5 m from the boundary.
    assert box.occupancy(1.0, clearance=0.49)[0, 0] == 0
    assert box.occupancy(1.0, clearance=0.5)[0, 0] == 1


def test_occupancy_rows_are_y_columns_are_x():
    maze = Maze.from_yaml_text("arena: [0, 0, 10, 5]\nwalls:\n  - [8, 3, 10, 5]\n")
    occ = maze.occupancy(0.5)
    assert occ.shape == (10, 20)  # (ny, nx)
    assert occ[9, 19] == 1 and occ[6, 16] == 1  # centre (8.25, 3.25) is inside
    assert occ[0, 19] == 0 and occ[9, 0] == 0
    assert occ[5, 16] == 0  # centre (8.25, 2.75): below the wall
    np.testing.assert_array_equal(maze.cell_of(np.array([8.3, 3.1]), 0.5), [6, 16])
    # Points outside the arena clip to the edge cells.
    np.testing.assert_array_equal(maze.cell_of(np.array([-3.0, 7.0]), 0.5), [9, 0])


# --- geodesic distance --------------------------------------------------------------------


def test_geodesic_in_open_arena_is_octile_distance():
    empty = Maze.from_yaml_text("arena: [0, 0, 10, 10]\n")
    goal = np.array([1.125, 1.125])  # a cell centre
    field = empty.geodesic(goal, resolution=RES, clearance=CLEAR)
    np.testing.assert_allclose(field.goal, goal)
    points = np.array([[6.125, 1.125], [6.125, 6.125], [6.125, 3.625], [1.125, 1.125]])
    # 8-connected grid: straight 5 m; diagonal 5 sqrt 2; (5, 2.5) = 2.5 sqrt2 + 2.5.
    expected = [5.0, 5 * math.sqrt(2), 2.5 * math.sqrt(2) + 2.5, 0.0]
    np.testing.assert_allclose(field.distance_at(points), expected, atol=1e-9)
    # Off a cell centre the offset to the centre is added.
    np.testing.assert_allclose(field.distance_at(np.array([6.2, 1.125])), 5.075, atol=1e-9)


def _around_two_corners(start, goal, c1, c2, r):
    """Length of the shortest path start -> over corners c1, c2 (each inflated to a circle of
    radius r) -> goal, for a wall whose top edge runs from c1 to c2 (start left, goal right).
    """
    start, goal, c1, c2 = map(np.asarray, (start, goal, c1, c2))

    def leg(p, c):
        d = np.linalg.norm(c - p)
        tangent = math.sqrt(d * d - r * r)
        # Heading of the tangent line (passing left of the corner going up), then the arc
        # that turns it to the horizontal.
        heading = math.atan2(c[1] - p[1], abs(c[0] - p[0])) + math.asin(r / d)
        return tangent + r * heading

    return leg(start, c1) + float(np.linalg.norm(c2 - c1)) + leg(goal, c2)


def test_geodesic_detour_against_hand_computation(detour):
    # Cells with clearance 0.3 m: the wall's inflated band covers column centres 3.875..6.125
    # up to row centre 8.125; the first free row over it is y = 8.375. From (3.625, 2.125)
    # (the free column hugging the wall) the grid route is straight: up 6.25 m, across
    # 6.375 - 3.625 = 2.75 m, down 6.25 m.
    start, goal = np.array([3.625, 2.125]), np.array([6.375, 2.125])
    field = detour.geodesic(goal, resolution=RES, clearance=CLEAR)
    grid = float(field.distance_at(start))
    assert grid == pytest.approx(6.25 + 2.75 + 6.25, abs=1e-9)
    # The continuous shortest path with 0.3 m clearance (tangents and arcs around the wall's
    # top corners): the grid is longer, by at most the 8-connected metric's error and a cell
    # at either end.
    exact = _around_two_corners(start, goal, (4.0, 8.0), (6.0, 8.0), CLEAR)
    assert exact == pytest.approx(14.693, abs=1e-3)
    assert exact <= grid <= exact * 1.0824 + 2 * RES
    # From further left the climb has 1.5 m of sideways travel: 6.25 + (sqrt2 - 1) 1.5 a side.
    far = float(field.distance_at(np.array([2.125, 2.125])))
    far_goal = detour.geodesic(np.array([7.875, 2.125]), resolution=RES, clearance=CLEAR)
    leg = 6.25 + (math.sqrt(2) - 1) * 1.5
    assert float(far_goal.distance_at(np.array([2.125, 2.125]))) == pytest.approx(
        2 * leg + 2.75, abs=1e-9
    )
    assert far == pytest.approx(leg + 2.75 + 6.25, abs=1e-9)
    # Straight across, the distance would be 2.75 m: the wall really forces the detour.
    assert grid > 5 * np.linalg.norm(goal - start)


def test_geodesic_unreachable_region_is_inf():
    split = Maze.from_yaml_text(SPLIT_YAML)
    field = split.geodesic(np.array([8.0, 5.0]), resolution=RES, clearance=CLEAR)
    assert np.isinf(field.distance_at(np.array([2.0, 5.0])))
    assert np.isfinite(field.distance_at(np.array([9.0, 1.0])))
    left = split.cell_centres(RES)[..., 0] < 4.0
    free = split.occupancy(RES, CLEAR) == 0
    assert np.isinf(field.distance[left & free]).all()
    assert np.isfinite(field.distance[~left & free]).all()
    with pytest.raises(MazeError, match="no start/goal pair"):
        split.sample_start_goal(
            1, np.random.default_rng(0), clearance=CLEAR, min_route=2.0,
            goals=np.array([[8.0, 5.0]]), max_route=0.1,
        )  # fmt: skip


def test_route_ends_at_goal_and_follows_the_field(detour):
    start, goal = np.array([3.7, 2.1]), np.array([6.375, 2.125])
    field = detour.geodesic(goal, resolution=RES, clearance=CLEAR)
    route = field.route(start)
    np.testing.assert_allclose(route[0], [3.625, 2.125])  # the start's cell centre
    np.testing.assert_allclose(route[-1], goal)  # the goal cell centre
    steps = np.linalg.norm(np.diff(route, axis=0), axis=-1)
    assert np.all((steps > 0) & (steps <= RES * math.sqrt(2) + 1e-9))
    # Its length is the grid distance of the start cell, and every cell has clearance.
    assert steps.sum() == pytest.approx(float(field.distance_at(route[0])), abs=1e-9)
    assert (detour.sdf(route) > CLEAR).all()
    # It goes over the wall's top.
    assert route[:, 1].max() == pytest.approx(8.375)
    # Distances fall monotonically along the route.
    assert np.all(np.diff(field.distance_at(route)) < 0)


def test_waypoint_moves_along_route_towards_goal(detour):
    start, goal = np.array([3.625, 2.125]), np.array([6.375, 2.125])
    field = detour.geodesic(goal, resolution=RES, clearance=CLEAR)
    # 1 m look-ahead = 4 cells up the straight climb.
    np.testing.assert_allclose(field.waypoint(start, lookahead=1.0), [3.625, 3.125])
    np.testing.assert_allclose(field.waypoint(start, lookahead=0.25), [3.625, 2.375])
    # Batched, with a point at the top of the climb: it heads across, not at the goal.
    pts = np.array([[3.625, 2.125], [3.625, 8.375], [6.375, 5.0]])
    wp = field.waypoint(pts, lookahead=1.0)
    assert wp.shape == (3, 2)
    np.testing.assert_allclose(wp[1], [4.625, 8.375])
    np.testing.assert_allclose(wp[2], [6.375, 4.125])
    before, after = field.distance_at(pts), field.distance_at(wp)
    np.testing.assert_allclose(before - after, 1.0, atol=0.3)
    route = field.route(start)
    for w in wp:
        assert np.min(np.linalg.norm(route - w, axis=-1)) < 1e-9
    # Within the last cells of the route the waypoint is the goal itself.
    np.testing.assert_allclose(field.waypoint(np.array([6.375, 2.4]), lookahead=3.0), goal)


def test_geodesic_field_is_cached(detour):
    a = detour.geodesic(np.array([6.3, 2.1]), resolution=RES, clearance=CLEAR)
    b = detour.geodesic(np.array([6.4, 2.2]), resolution=RES, clearance=CLEAR)  # same cell
    assert a is b
    c = detour.geodesic(np.array([6.4, 2.2]), resolution=RES, clearance=0.5)
    assert c is not a


def test_blocked_points_read_the_nearest_free_cell(detour):
    field = detour.geodesic(np.array([6.375, 2.125]), resolution=RES, clearance=CLEAR)
    # (3.875, 2.125) is inside the wall's clearance band; its nearest free cell is
    # (3.625, 2.125), 0.25 m away.
    d = float(field.distance_at(np.array([3.875, 2.125])))
    assert d == pytest.approx(15.25 + 0.25, abs=1e-9)


# --- maze file errors ---------------------------------------------------------------------


def _write(tmp_path, text: str, name: str = "m.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [8, 8, 12, 9]\n", "wall 0 .* outside the arena"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [-1, 2, 3, 4]\n", "outside the arena"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [0, 0, 10, 10]\n", "no free cell"),
        (
            "arena: [0, 0, 10, 10]\nwalls:\n  - [0, 0, 5, 10]\n  - [5, 0, 10, 10]\n",
            "no free cell",
        ),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [1, 2, 3]\n", r"wall 0 must be four numbers"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [1, 2, 3, 4, 5]\n", "four numbers"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [5, 1, 4, 2]\n", "malformed: need xmin < xmax"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [1, 2, 1, 3]\n", "malformed"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [1, 3, 2, 3]\n", "ymin < ymax"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [a, 1, 2, 3]\n", "four numbers"),
        ("arena: [0, 0, 10, 10]\nwalls:\n  - [true, 1, 2, 3]\n", "four numbers"),
        ("arena: [0, 0, 10]\n", "arena must be four numbers"),
        ("arena: [10, 0, 0, 10]\n", "arena is malformed"),
        ("walls: []\n", "arena must be four numbers"),
        ("arena: [0, 0, 10, 10]\nwalls: [1, 2, 3, 4]\n", "wall 0 must be four numbers"),
        ("arena: [0, 0, 10, 10]\nwalls: {a: 1}\n", "walls must be a list"),
        ("arena: [0, 0, 10, 10]\nwall_height: -1\n", "wall_height must be a positive"),
        ("arena: [0, 0, 10, 10]\ncolour: red\n", r"unknown keys \['colour'\]"),
        ("arena: [0, 0\nwalls: [\n", "not valid YAML"),
        ("- [0, 0, 10, 10]\n", "expected a mapping"),
        ("", "expected a mapping"),
    ],
)
def test_maze_file_errors_name_the_problem_and_file(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(MazeError, match=message) as info:
        load_maze(path)
    assert str(path) in str(info.value)
    # The same text as a string names its source.
    with pytest.raises(MazeError, match=message) as info:
        Maze.from_yaml_text(text, source="inline test")
    assert "inline test" in str(info.value)


def test_maze_error_is_a_value_error():
    assert issubclass(MazeError, ValueError)


def test_unknown_maze_name_lists_shipped_mazes():
    assert "paper" in shipped_mazes()
    with pytest.raises(MazeError, match="unknown maze name 'labyrinth'") as info:
        load_maze("labyrinth")
    assert "paper" in str(info.value)


def test_missing_file(tmp_path):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(MazeError, match="maze file not found") as info:
        load_maze(missing)
    assert str(missing) in str(info.value)
    with pytest.raises(MazeError, match="not found"):
        load_maze(str(tmp_path / "sub" / "other"))


def test_valid_file_loads_by_path(tmp_path):
    path = _write(tmp_path, BOX_YAML + "wall_height: 0.8\n", "custom.yml")
    maze = load_maze(path)
    assert maze.name == "box" and maze.wall_height == 0.8
    assert maze.arena == (0.0, 0.0, 10.0, 10.0)
    np.testing.assert_array_equal(maze.walls, [[4.0, 4.0, 6.0, 6.0]])
    # Without a name the file's stem names it.
    unnamed = load_maze(_write(tmp_path, "arena: [0, 0, 3, 3]\n", "little_room.yaml"))
    assert unnamed.name == "little_room"


# --- the shipped paper maze ---------------------------------------------------------------

START, GOAL = np.array([-11.0, -11.0]), np.array([11.0, 11.0])


def test_paper_maze_arena(paper):
    assert paper.name == "paper"
    assert paper.arena == (-15.0, -15.0, 15.0, 15.0)
    assert paper.size == (30.0, 30.0)
    assert paper.walls.shape[1] == 4 and len(paper.walls) > 0


def test_twin_is_the_first_layout_symmetric_under_x_y_swap():
    twin = load_maze("twin")
    assert twin.name == "twin" and twin.arena == (-15.0, -15.0, 15.0, 15.0)
    swapped = twin.walls[:, [1, 0, 3, 2]]
    assert {tuple(w) for w in swapped} == {tuple(w) for w in twin.walls}


def test_paper_route_length_bounds(paper):
    field = paper.geodesic(GOAL)
    length = float(field.distance_at(START))
    # Reachable within the horizon H = 176 steps at a 0.42 m average step, with margin.
    assert length < 0.6 * 176 * 0.42
    assert length >= 31.0
    # Never shorter than the straight line.
    assert length >= np.linalg.norm(GOAL - START)
    route = field.route(START)
    assert np.linalg.norm(route[-1] - GOAL) < RES
    assert (paper.sdf(route) > 0.3).all()


def _with_extra_walls(maze: Maze, extra) -> Maze:
    return Maze(maze.name, maze.arena, np.vstack([maze.walls, extra]), maze.wall_height)


UPPER_LEFT = [-7.5, 3.5, -3.5, 7.5]  # the central ring's corners either side of the core
LOWER_RIGHT = [3.5, -7.5, 7.5, -3.5]


def _route(maze: Maze, clearance: float = 0.3) -> float:
    return float(maze.geodesic(GOAL, clearance=clearance).distance_at(START))


def test_paper_has_one_shortest_route_and_a_second_at_least_15_percent_longer(paper):
    shortest = _route(paper)
    # The upper-left side of the core is walled up: blocking it changes nothing ...
    assert _route(_with_extra_walls(paper, [UPPER_LEFT])) == pytest.approx(shortest)
    # ... and blocking the lower-right side leaves only the outer ring, 30 % longer.
    second = _route(_with_extra_walls(paper, [LOWER_RIGHT]))
    assert 1.15 * shortest < second < np.inf
    # Both routes are at least 2 m wide: a car can pass another (1 m from either wall).
    assert _route(paper, clearance=0.99) < np.inf
    assert _route(_with_extra_walls(paper, [LOWER_RIGHT]), clearance=0.99) < np.inf


def test_twin_has_two_short_routes():
    twin = load_maze("twin")
    shortest = _route(twin)
    # Blocking the ring on one side of the core leaves the other side's route, as short.
    for block in (UPPER_LEFT, LOWER_RIGHT):
        assert _route(_with_extra_walls(twin, [block])) <= 1.1 * shortest
    # Blocking both leaves only the outer ring: clearly longer, but still a route.
    assert 1.2 * shortest < _route(_with_extra_walls(twin, [UPPER_LEFT, LOWER_RIGHT])) < np.inf


def test_paper_shortest_route_passes_right_of_the_core(paper):
    route = paper.geodesic(GOAL).route(START)

    def visits(x0, y0, x1, y1):
        x, y = route[:, 0], route[:, 1]
        return bool(((x > x0) & (x < x1) & (y > y0) & (y < y1)).any())

    # Through the central ring's lower-right corner, never its walled-up upper-left ...
    assert visits(*LOWER_RIGHT) and not visits(*UPPER_LEFT)
    # ... and never along the outer ring's corridors beside the inner blocks.
    assert not visits(-15.0, -4.0, -11.5, 7.5) and not visits(-7.5, 11.5, 4.0, 15.0)
    assert not visits(-4.0, -15.0, 7.5, -11.5) and not visits(11.5, -7.5, 15.0, 4.0)


def test_paper_start_goal_sampling(paper):
    rng = np.random.default_rng(7)
    clearance, lo, hi = 0.5, 10.0, 30.0
    starts, goals = paper.sample_start_goal(6, rng, clearance=clearance, min_route=lo, max_route=hi)
    assert starts.shape == goals.shape == (6, 2)
    assert (paper.sdf(starts) >= clearance).all()
    assert (paper.sdf(goals) >= clearance).all()
    for s, g in zip(starts, goals, strict=True):
        route = float(paper.geodesic(g, clearance=clearance).distance_at(s))
        assert lo <= route <= hi
    # From a goal pool: every goal is one of the pool.
    pool = paper.sample_free_points(4, np.random.default_rng(1), clearance=clearance)
    starts, goals = paper.sample_start_goal(
        5, rng, clearance=clearance, min_route=5.0, max_route=20.0, goals=pool
    )
    assert all(any(np.array_equal(g, p) for p in pool) for g in goals)
    for s, g in zip(starts, goals, strict=True):
        route = float(paper.geodesic(g, clearance=clearance).distance_at(s))
        assert 5.0 <= route <= 20.0
        assert paper.sdf(s) >= clearance


def test_sample_free_points(paper):
    pts = paper.sample_free_points(200, np.random.default_rng(3), clearance=0.4)
    assert pts.shape == (200, 2)
    assert (paper.sdf(pts) >= 0.4).all()
    assert (pts >= -15).all() and (pts <= 15).all()
    again = paper.sample_free_points(200, np.random.default_rng(3), clearance=0.4)
    np.testing.assert_array_equal(pts, again)
