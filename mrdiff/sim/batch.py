"""M copies of a world stepped together on `mujoco.batch.Batch` (C++ thread pool).

Only state fields (qpos, qvel, ctrl) are read or written: they are live views, while derived
fields lag a substep (docs/architecture.md, "Physics: MuJoCo 4.0.1, batched").
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco.batch import Batch

from mrdiff.sim.car import ACTUATORS, SimConfig, action_to_ctrl, car_geometry
from mrdiff.sim.worlds import car_prefix

__all__ = ["BatchSim", "yaw_to_quat", "quat_to_yaw"]

_SPAWN_HEIGHT = 0.08  # chassis centre; the wheels settle 5 mm onto the ground


def yaw_to_quat(yaw: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions [..., 4] of rotations by yaw about +z."""
    half = np.asarray(yaw) / 2
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def quat_to_yaw(quat: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(quat, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class BatchSim:
    """n_worlds copies of `model` (which holds n_cars cars), one control period a step.

    State per car: (x, y, yaw, vx, vy), world frame, metres, radians, m/s.
    """

    def __init__(self, model: mujoco.MjModel, n_worlds: int, n_cars: int, sim: SimConfig):
        if n_worlds < 1:
            raise ValueError(f"n_worlds must be >= 1, got {n_worlds}")
        self.model, self.sim = model, sim
        self.n_worlds, self.n_cars = n_worlds, n_cars
        self.geometry = car_geometry()
        self.batch = Batch(model, n_worlds, nthread=sim.nthread)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")
        roots = [model.joint(f"{car_prefix(i)}root") for i in range(n_cars)]
        self._qpos_adr = np.array([j.qposadr[0] for j in roots])
        self._dof_adr = np.array([j.dofadr[0] for j in roots])
        self._ctrl_adr = np.array(
            [
                [model.actuator(f"{car_prefix(i)}{name}").id for name in ACTUATORS]
                for i in range(n_cars)
            ]
        )
        self._all = np.arange(n_worlds)

    def reset(self, ids: np.ndarray, poses: np.ndarray) -> None:
        """Put worlds `ids` [k] back to rest with cars at poses [k, n_cars, 3] = (x, y, yaw)."""
        ids = np.asarray(ids, dtype=np.int64)
        if len(ids) == 0:
            return
        poses = np.asarray(poses, dtype=float).reshape(len(ids), self.n_cars, 3)
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        rows = ids[:, None]
        adr = self._qpos_adr[None, :]
        self.qpos[rows, adr] = poses[..., 0]
        self.qpos[rows, adr + 1] = poses[..., 1]
        self.qpos[rows, adr + 2] = _SPAWN_HEIGHT
        quat = yaw_to_quat(poses[..., 2])
        for k in range(4):
            self.qpos[rows, adr + 3 + k] = quat[..., k]
        self.ctrl[ids] = 0.0
        self.batch.forward(ids)

    def step(self, actions: np.ndarray) -> None:
        """Apply normalised actions [n_worlds, n_cars, 2] for one control period."""
        ctrl = action_to_ctrl(actions, self.geometry)  # [M, n_cars, 6]
        self.ctrl[:, self._ctrl_adr.ravel()] = ctrl.reshape(self.n_worlds, -1)
        self.batch.step(nstep=self.sim.substeps)

    def states(self) -> np.ndarray:
        """[n_worlds, n_cars, 5] = (x, y, yaw, vx, vy) of every car."""
        qpos, qvel, adr, dof = self.qpos, self.qvel, self._qpos_adr, self._dof_adr
        quat = np.stack([qpos[:, adr + k] for k in range(3, 7)], axis=-1)
        return np.stack(
            [qpos[:, adr], qpos[:, adr + 1], quat_to_yaw(quat), qvel[:, dof], qvel[:, dof + 1]],
            axis=-1,
        )

    def errors(self) -> list[str]:
        """Messages of the worlds whose last call failed (e.g. unstable physics)."""
        return [msg for i in range(self.n_worlds) if (msg := self.batch.error(i))]
