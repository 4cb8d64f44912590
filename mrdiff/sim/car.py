"""The car: its geometry read off the MJCF, and the mapping from normalised actions to servos."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from mrdiff.bounds import NonNegativeInt, Positive

__all__ = ["CAR_XML", "CarGeometry", "SimConfig", "car_geometry", "action_to_ctrl", "ACTUATORS"]

CAR_XML = resources.files("mrdiff") / "sim" / "assets" / "car.xml"

# Actuator order inside one car; `action_to_ctrl` fills them in this order.
ACTUATORS = ("steer_fl", "steer_fr", "drive_fl", "drive_fr", "drive_rl", "drive_rr")

# The bounding radius of the paper's Leatherback robot; the MJCF bumper has this radius.
ROBOT_RADIUS = 0.254


@dataclass(frozen=True)
class SimConfig:
    """Physics and control timing shared by every world."""

    timestep: Positive = 0.02
    """MuJoCo step (s). 0.02 s keeps the 0.254 m bumper from tunnelling a 0.4 m wall at 3 m/s."""
    control_period: Positive = 0.14
    """Seconds between actions. At the car's 3 m/s top speed the paper maze's lower-left to
    upper-right route (about 36 m) takes about 85 steps, and a realistic 2.2 m/s average
    about 115: well inside the horizon H = 176."""
    nthread: NonNegativeInt = 0
    """Threads of the batched simulator (0: every CPU)."""

    def __post_init__(self) -> None:
        if self.timestep <= 0 or self.control_period <= 0:
            raise ValueError(
                f"timestep and control_period must be positive, got {self.timestep}, "
                f"{self.control_period}"
            )
        ratio = self.control_period / self.timestep
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                f"control_period {self.control_period} s must be a whole number of physics "
                f"steps of {self.timestep} s"
            )
        if self.nthread < 0:
            raise ValueError(f"nthread must be >= 0 (0: all CPUs), got {self.nthread}")

    @property
    def substeps(self) -> int:
        return round(self.control_period / self.timestep)


@dataclass(frozen=True)
class CarGeometry:
    """Dimensions of the car, read from its MJCF so that the XML stays the single source."""

    wheelbase: float
    track: float
    wheel_radius: float
    max_steer: float
    max_wheel_speed: float
    radius: float

    @property
    def top_speed(self) -> float:
        """Rim speed at full throttle (m/s)."""
        return self.max_wheel_speed * self.wheel_radius


def car_geometry() -> CarGeometry:
    model = mujoco.MjModel.from_xml_path(str(CAR_XML))
    front = model.body("steer_fl").pos
    rear = model.body("wheel_rl").pos
    return CarGeometry(
        wheelbase=float(front[0] - rear[0]),
        track=float(2 * abs(front[1])),
        wheel_radius=float(model.geom_size[model.body("wheel_rl").geomadr[0], 0]),
        max_steer=float(model.numeric("max_steer").data[0]),
        max_wheel_speed=float(model.actuator("drive_rl").ctrlrange[1]),
        radius=float(model.geom("bumper").size[0]),
    )


def action_to_ctrl(actions: np.ndarray, geometry: CarGeometry) -> np.ndarray:
    """Normalised actions [..., 2] = (throttle, steering) in [-1, 1] to servo targets [..., 6].

    Throttle scales the wheel speed target; steering sets the angle of a virtual centre
    wheel, from which each front wheel's angle follows Ackermann geometry
    (tan(delta_left) = L tan(delta) / (L - W/2 tan(delta)), and + for the right wheel).
    """
    actions = np.clip(np.asarray(actions, dtype=float), -1.0, 1.0)
    throttle, steer = actions[..., 0], actions[..., 1]
    tan_delta = np.tan(steer * geometry.max_steer)
    length, half_track = geometry.wheelbase, geometry.track / 2
    left = np.arctan(length * tan_delta / (length - half_track * tan_delta))
    right = np.arctan(length * tan_delta / (length + half_track * tan_delta))
    wheel = throttle * geometry.max_wheel_speed
    return np.stack([left, right, wheel, wheel, wheel, wheel], axis=-1)
