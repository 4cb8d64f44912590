"""MuJoCo worlds: a maze with its walls as boxes, or open ground; N cars attached to either."""

from __future__ import annotations

import mujoco
import numpy as np

from mrdiff.maze import Maze
from mrdiff.sim.car import CAR_XML, SimConfig

__all__ = ["maze_world", "open_world", "car_prefix", "CONTACT_SENSORS"]

_WALL_RGBA = [0.55, 0.55, 0.6, 1.0]
_CAR_RGBA = np.array(
    [[0.85, 0.3, 0.1], [0.1, 0.45, 0.85], [0.2, 0.7, 0.3], [0.6, 0.3, 0.75], [0.9, 0.75, 0.1]]
)
_BOUNDARY_THICKNESS = 0.5


def car_prefix(index: int) -> str:
    return f"car{index}/"


def _world_spec(sim: SimConfig, ground_half: float) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.timestep = sim.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.worldbody.add_geom(
        name="ground",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[ground_half, ground_half, 0.1],
        contype=1,
        conaffinity=1,
        rgba=[0.9, 0.9, 0.88, 1.0],
    )
    return spec


def _add_box(spec: mujoco.MjSpec, name: str, box: np.ndarray, height: float) -> None:
    x0, y0, x1, y1 = box
    spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[(x0 + x1) / 2, (y0 + y1) / 2, height / 2],
        size=[(x1 - x0) / 2, (y1 - y0) / 2, height / 2],
        contype=2,
        conaffinity=2,
        rgba=_WALL_RGBA,
    )


def _attach_cars(spec: mujoco.MjSpec, n_cars: int, spacing_origin: np.ndarray) -> None:
    for i in range(n_cars):
        car = mujoco.MjSpec.from_file(str(CAR_XML))
        colour = _CAR_RGBA[i % len(_CAR_RGBA)]
        car.geom("chassis").rgba = [*colour, 1.0]
        car.geom("bumper").rgba = [*colour, 0.15]
        # Default poses are overwritten at every reset; spread them so none overlap.
        frame = spec.worldbody.add_frame(pos=[*(spacing_origin + [i * 1.0, 0.0]), 0.0])
        frame.attach_body(car.body("car"), car_prefix(i), "")


# Per car, the number of contacts in MuJoCo's contact list (a "found" contact sensor):
# car_bumper touches only other cars' capsules, bumper only walls (the world body's geoms).
CONTACT_SENSORS = {"car": ("car_bumper", None), "wall": ("bumper", "world")}


def _add_contact_sensors(spec: mujoco.MjSpec, n_cars: int) -> None:
    for i in range(n_cars):
        for kind, (geom, other) in CONTACT_SENSORS.items():
            spec.add_sensor(
                name=f"{car_prefix(i)}{kind}_contact",
                type=mujoco.mjtSensor.mjSENS_CONTACT,
                objtype=mujoco.mjtObj.mjOBJ_GEOM,
                objname=f"{car_prefix(i)}{geom}",
                reftype=mujoco.mjtObj.mjOBJ_BODY if other else mujoco.mjtObj.mjOBJ_UNKNOWN,
                refname=other or "",
                intprm=[1, 0, 1],  # data "found", no reduction, one slot: the match count
            )


def maze_world(
    maze: Maze, n_cars: int = 1, sim: SimConfig | None = None, *, contact_sensors: bool = False
) -> mujoco.MjModel:
    """The maze's walls and outer boundary as boxes of its wall height, with n_cars cars;
    with contact_sensors, the sensors of CONTACT_SENSORS for every car."""
    sim = sim or SimConfig()
    x0, y0, x1, y1 = maze.arena
    t = _BOUNDARY_THICKNESS
    spec = _world_spec(sim, ground_half=max(x1 - x0, y1 - y0) / 2 + 2 * t + abs(x0 + x1))
    boundary = np.array(
        [
            [x0 - t, y0 - t, x1 + t, y0],
            [x0 - t, y1, x1 + t, y1 + t],
            [x0 - t, y0, x0, y1],
            [x1, y0, x1 + t, y1],
        ]
    )
    for i, box in enumerate(boundary):
        _add_box(spec, f"boundary{i}", box, maze.wall_height)
    for i, box in enumerate(maze.walls):
        _add_box(spec, f"wall{i}", box, maze.wall_height)
    free = maze.sample_free_points(1, np.random.default_rng(0), clearance=0.5)[0]
    _attach_cars(spec, n_cars, free)
    if contact_sensors:
        _add_contact_sensors(spec, n_cars)
    return spec.compile()


def open_world(n_cars: int, sim: SimConfig | None = None, half_size: float = 100.0):
    """Flat open ground (no walls) with n_cars cars."""
    spec = _world_spec(sim or SimConfig(), ground_half=half_size)
    _attach_cars(spec, n_cars, np.zeros(2))
    return spec.compile()
