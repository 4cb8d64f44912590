"""MuJoCo physics sanity for the car: driving, steering, walls, car contacts, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrdiff.maze import Maze
from mrdiff.sim.batch import BatchSim, quat_to_yaw, yaw_to_quat
from mrdiff.sim.car import SimConfig, action_to_ctrl, car_geometry
from mrdiff.sim.worlds import maze_world, open_world

GEOM = car_geometry()
RADIUS = GEOM.radius  # 0.254 m, the paper's bounding radius
SIM = SimConfig(nthread=1)  # the default timing: 7 physics steps of 0.02 s per action
# One action per physics step, so that a test sees every physics state.
FINE = SimConfig(timestep=SIM.timestep, control_period=SIM.timestep, nthread=1)

BOX_MAZE = Maze.from_yaml_text("name: box\narena: [0, 0, 10, 10]\nwalls:\n  - [4, 4, 6, 6]\n")


def _sim(model, poses, sim: SimConfig = SIM) -> BatchSim:
    poses = np.asarray(poses, dtype=float)
    batch = BatchSim(model, len(poses), poses.shape[1], sim)
    batch.reset(np.arange(len(poses)), poses)
    return batch


def _run(batch: BatchSim, actions: np.ndarray, steps: int) -> np.ndarray:
    """Step with fixed actions; states [steps, n_worlds, n_cars, 5] after each step."""
    out = []
    for _ in range(steps):
        batch.step(actions)
        out.append(batch.states().copy())
    assert batch.errors() == []
    return np.array(out)


@pytest.fixture(scope="module")
def one_car():
    return open_world(1, SIM)


def test_car_geometry_is_read_from_the_mjcf():
    assert GEOM.wheelbase == pytest.approx(0.30)
    assert GEOM.track == pytest.approx(0.23)
    assert GEOM.wheel_radius == pytest.approx(0.055)
    assert GEOM.max_steer == pytest.approx(0.45)
    assert GEOM.radius == pytest.approx(0.254)
    assert GEOM.top_speed == pytest.approx(54.5 * 0.055)


def test_yaw_quaternion_round_trip():
    yaw = np.array([0.0, 0.3, -1.2, np.pi / 2, 3.0])
    q = yaw_to_quat(yaw)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0)
    np.testing.assert_allclose(quat_to_yaw(q), yaw, atol=1e-12)


def test_reset_places_cars_at_rest(one_car):
    poses = [[[1.0, 2.0, 0.5]], [[-3.0, 4.0, -2.0]]]
    states = _sim(one_car, poses).states()
    np.testing.assert_allclose(states[..., :3], poses, atol=1e-12)
    np.testing.assert_array_equal(states[..., 3:], 0.0)


# --- driving ------------------------------------------------------------------------------


def test_full_throttle_drives_forward_along_the_heading(one_car):
    yaws = np.array([0.0, np.pi / 2, 3 * np.pi / 4, -2.0])
    batch = _sim(one_car, [[[0.0, 0.0, y]] for y in yaws])
    actions = np.zeros((4, 1, 2))
    actions[..., 0] = 1.0
    states = _run(batch, actions, 30)[:, :, 0]  # [T, world, 5], 4.2 s
    x, y = states[..., 0], states[..., 1]
    # yaw 0: x grows every step, y stays put; yaw pi/2: y grows, x stays put.
    assert np.all(np.diff(x[:, 0]) > 0) and np.abs(y[:, 0]).max() < 0.02
    assert np.all(np.diff(y[:, 1]) > 0) and np.abs(x[:, 1]).max() < 0.02
    # Every car moved along its heading, and kept it.
    final = states[-1]
    heading = np.arctan2(final[:, 1], final[:, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading - yaws))), 0.0, atol=0.01)
    np.testing.assert_allclose(np.angle(np.exp(1j * (final[:, 2] - yaws))), 0.0, atol=0.01)
    # Top speed within 10 % of the rim speed at full throttle, along the heading.
    speed = np.hypot(final[:, 3], final[:, 4])
    np.testing.assert_allclose(speed, GEOM.top_speed, rtol=0.1)
    velocity_heading = np.arctan2(final[:, 4], final[:, 3])
    np.testing.assert_allclose(np.angle(np.exp(1j * (velocity_heading - yaws))), 0.0, atol=0.01)
    # It took a while to get there: 4.2 s at top speed would be 12.6 m.
    distance = np.hypot(final[:, 0], final[:, 1])
    assert np.all(distance > 0.7 * 30 * SIM.control_period * GEOM.top_speed)
    assert np.all(distance < 30 * SIM.control_period * GEOM.top_speed)


def test_reverse_throttle_drives_backwards(one_car):
    batch = _sim(one_car, [[[0.0, 0.0, 0.0]]])
    states = _run(batch, np.array([[[-1.0, 0.0]]]), 15)[:, 0, 0]
    assert np.all(np.diff(states[:, 0]) < 0)
    assert states[-1, 3] < -0.8 * GEOM.top_speed


def test_zero_throttle_stays_put(one_car):
    batch = _sim(one_car, [[[2.0, -1.0, 0.7]]])
    states = _run(batch, np.zeros((1, 1, 2)), 10)[:, 0, 0]
    np.testing.assert_allclose(states[:, :3], [[2.0, -1.0, 0.7]] * 10, atol=2e-3)


def test_steering_turns_counter_clockwise_for_positive(one_car):
    steer = np.array([1.0, -1.0, 0.5, -0.5, 0.0])
    batch = _sim(one_car, [[[0.0, 0.0, 0.0]]] * len(steer))
    actions = np.stack([np.ones_like(steer), steer], -1)[:, None, :]
    states = _run(batch, actions, 12)[:, :, 0]  # 1.68 s
    yaw = np.unwrap(states[..., 2], axis=0)
    turned = yaw[-1]
    assert turned[0] > 0.5 and turned[2] > 0.3  # counter-clockwise
    assert turned[1] < -0.5 and turned[3] < -0.3  # clockwise
    assert abs(turned[4]) < 0.01
    assert turned[0] > turned[2] > 0  # more steering, faster turn
    # The yaw grows step by step, and the car curves to its left (y > 0).
    assert np.all(np.diff(yaw[:, 0]) > 0) and np.all(np.diff(yaw[:, 1]) < 0)
    assert states[-1, 0, 1] > 0.3 and states[-1, 1, 1] < -0.3
    # Left and right turns are mirror images.
    np.testing.assert_allclose(yaw[:, 0], -yaw[:, 1], atol=1e-3)
    np.testing.assert_allclose(states[:, 0, 1], -states[:, 1, 1], atol=1e-3)
    np.testing.assert_allclose(states[:, 0, 0], states[:, 1, 0], atol=1e-3)


# --- contacts -----------------------------------------------------------------------------


def test_a_wall_stops_the_car():
    model = maze_world(BOX_MAZE, 1, FINE)
    poses = [
        [[1.5, 5.0, 0.0]],  # at the box's left face x = 4
        [[5.0, 8.5, -np.pi / 2]],  # down onto its top face y = 6
        [[8.0, 2.0, 0.0]],  # at the arena boundary x = 10
        [[2.0, 8.0, np.pi / 2]],  # at the boundary y = 10
        [[1.5, 4.6, 0.4]],  # obliquely at the left face
        [[2.0, 2.0, np.pi / 4]],  # at the box's corner (4, 4)
    ]
    batch = _sim(model, poses, FINE)
    actions = np.zeros((len(poses), 1, 2))
    actions[..., 0] = 1.0
    states = _run(batch, actions, 400)[:, :, 0]  # 8 s, every physics step
    sdf = BOX_MAZE.sdf(states[..., :2])  # [T, world]
    # Contact is first seen after the step that made it: at 3 m/s the bumper can be up to
    # one physics step (6 cm) into the wall, never more, and never through it.
    assert sdf.min() >= RADIUS - (GEOM.top_speed * FINE.timestep + 0.01)
    assert np.all(states[:, 0, 0] < 4.0 - RADIUS + GEOM.top_speed * FINE.timestep)
    # Pushed at full throttle, the head-on cars rest with the bumper on the face.
    final = states[-1, :4]
    np.testing.assert_allclose(sdf[-1, :4], RADIUS, atol=0.02)
    assert np.hypot(final[:, 3], final[:, 4]).max() < 0.05
    resting = [[4 - RADIUS, 5], [5, 6 + RADIUS], [10 - RADIUS, 2], [2, 10 - RADIUS]]
    np.testing.assert_allclose(final[:, :2], resting, atol=0.02)


def test_wall_stops_the_car_at_the_default_control_period():
    model = maze_world(BOX_MAZE, 1, SIM)
    batch = _sim(model, [[[1.0, 5.0, 0.0]], [[1.3, 5.0, 0.0]], [[1.6, 5.0, 0.0]]])
    states = _run(batch, np.array([[[1.0, 0.0]]] * 3), 30)[:, :, 0]
    sdf = BOX_MAZE.sdf(states[..., :2])
    assert sdf.min() >= RADIUS - (GEOM.top_speed * SIM.timestep + 0.01)
    np.testing.assert_allclose(states[-1, :, 0], 4 - RADIUS, atol=0.02)


def _tilt(batch: BatchSim) -> np.ndarray:
    """Angle [n_worlds, n_cars] between each chassis' up axis and the world's (rad)."""
    q = np.stack([batch.qpos[:, batch._qpos_adr + k] for k in range(3, 7)], axis=-1)
    x, y = q[..., 1], q[..., 2]
    return np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))


def test_cars_driven_at_each_other_stop_apart():
    model = open_world(2, FINE)
    # Head-on at four throttles; the last world full throttle 0.1 m off centre.
    throttle = np.array([1.0, 0.75, 0.5, 0.35, 1.0])
    offset = np.array([0.0, 0.0, 0.0, 0.0, 0.1])
    head_on = offset == 0
    n = len(throttle)
    poses = np.zeros((n, 2, 3))
    poses[:, 0] = np.stack([np.full(n, -1.5), offset / 2, np.zeros(n)], -1)
    poses[:, 1] = np.stack([np.full(n, 1.5), -offset / 2, np.full(n, np.pi)], -1)
    batch = _sim(model, poses, FINE)
    actions = np.zeros((n, 2, 2))
    actions[..., 0] = throttle[:, None]
    states, tilt = [], np.zeros(n)
    for _ in range(400):  # 8 s, every physics step
        batch.step(actions)
        states.append(batch.states().copy())
        tilt = np.maximum(tilt, _tilt(batch).max(axis=1))
    assert batch.errors() == []
    states = np.array(states)
    gap = np.linalg.norm(states[:, :, 0, :2] - states[:, :, 1, :2], axis=-1)  # [T, world]
    # They meet: the bumpers (2 x 0.254 m) touch.
    assert np.all(gap.min(axis=0) < 2 * RADIUS)
    # At a closing speed v the bumpers overlap at most about one physics step (v dt) when
    # they meet; the cars stay on their wheels and never pass through or over each other.
    closing = 2 * throttle * GEOM.top_speed
    assert np.all(gap.min(axis=0) >= 2 * RADIUS - closing * FINE.timestep - 0.03)
    assert np.all(tilt < 1.0)
    assert np.all(states[:, head_on, 0, 0] < states[:, head_on, 1, 0])
    # Head-on they end stopped, pushing against each other, centres about 2 radii apart.
    last = states[-100:, head_on]  # the last 2 s
    assert np.all(gap[-100:, head_on] >= 0.48)
    assert np.all(gap[-100:, head_on] <= 2 * RADIUS + 0.05)
    assert np.linalg.norm(last[-1, ..., :2] - last[0, ..., :2], axis=-1).max() < 0.05


# --- determinism and resets ---------------------------------------------------------------


def test_same_actions_and_reset_give_identical_states():
    sim = SimConfig()  # every CPU: the thread pool must not change the result
    model = maze_world(BOX_MAZE, 2, sim)
    poses = np.array([[[1.0, 1.0, 0.0], [8.0, 8.0, 2.0]], [[2.0, 8.0, -1.0], [8.0, 2.0, 1.0]]])
    poses = np.concatenate([poses, poses[::-1]])  # 4 worlds
    actions = np.random.default_rng(0).uniform(-1, 1, size=(25, 4, 2, 2))
    runs = []
    for _ in range(2):
        batch = BatchSim(maze_world(BOX_MAZE, 2, sim), 4, 2, sim)
        batch.reset(np.arange(4), poses)
        for a in actions:
            batch.step(a)
        runs.append((batch.states().copy(), batch.qpos.copy()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert not np.allclose(runs[0][0][..., :3], poses)  # the cars did move
    # And the same model reused gives the same again.
    batch = BatchSim(model, 4, 2, sim)
    batch.reset(np.arange(4), poses)
    for a in actions:
        batch.step(a)
    np.testing.assert_array_equal(batch.states(), runs[0][0])


def test_reset_by_index_resets_only_those_worlds(one_car):
    batch = _sim(one_car, [[[0.0, 0.0, 0.0]], [[5.0, 5.0, 1.0]], [[-5.0, 3.0, 2.0]]])
    _run(batch, np.array([[[1.0, 0.3]]] * 3), 10)
    before = batch.states().copy()
    qpos_before = batch.qpos.copy()
    batch.reset(np.array([1]), np.array([[[1.0, 2.0, 0.5]]]))
    after = batch.states()
    np.testing.assert_allclose(after[1, 0], [1.0, 2.0, 0.5, 0.0, 0.0], atol=1e-12)
    assert np.all(batch.qvel[1] == 0.0) and np.all(batch.ctrl[1] == 0.0)
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    np.testing.assert_array_equal(batch.qpos[[0, 2]], qpos_before[[0, 2]])
    # The reset world then runs exactly as a freshly built one at the same pose.
    fresh = _sim(one_car, [[[1.0, 2.0, 0.5]]])
    rng = np.random.default_rng(1)
    for _ in range(15):
        a = rng.uniform(-1, 1, size=(3, 1, 2))
        batch.step(a)
        fresh.step(a[1:2])
    np.testing.assert_array_equal(batch.states()[1], fresh.states()[0])
    # An empty reset is a no-op.
    snapshot = batch.qpos.copy()
    batch.reset(np.array([], dtype=int), np.zeros((0, 1, 3)))
    np.testing.assert_array_equal(batch.qpos, snapshot)


# --- actions and configuration ------------------------------------------------------------


def test_action_to_ctrl_ackermann():
    zero = action_to_ctrl(np.array([0.7, 0.0]), GEOM)
    assert zero.shape == (6,)
    assert zero[0] == zero[1] == 0.0
    np.testing.assert_allclose(zero[2:], 0.7 * GEOM.max_wheel_speed)
    for steer in (0.25, 0.5, 1.0):
        left, right = action_to_ctrl(np.array([0.0, steer]), GEOM)[:2]
        assert left > right > 0  # the inner (left) wheel steers more in a left turn
        # Ackermann: both wheels turn about one point on the rear axle line.
        assert 1 / math.tan(right) - 1 / math.tan(left) == pytest.approx(
            GEOM.track / GEOM.wheelbase
        )
        # Mirror image for the opposite command.
        mirror = action_to_ctrl(np.array([0.0, -steer]), GEOM)[:2]
        np.testing.assert_allclose(mirror, [-right, -left])
    # By hand at full left: tan(0.45) = 0.483055, L = 0.30, W/2 = 0.115:
    # left = atan(0.30 * 0.483055 / (0.30 - 0.115 * 0.483055)) = atan(0.592829) = 0.53513,
    # right = atan(0.30 * 0.483055 / (0.30 + 0.115 * 0.483055)) = atan(0.407582) = 0.38703.
    full = action_to_ctrl(np.array([1.0, 1.0]), GEOM)
    np.testing.assert_allclose(full[:2], [0.53513, 0.38703], atol=5e-5)
    np.testing.assert_allclose(full[2:], 54.5)
    # Out-of-range actions are clipped; batches keep their leading shape.
    np.testing.assert_array_equal(action_to_ctrl(np.array([3.0, 2.0]), GEOM), full)
    batch = action_to_ctrl(np.zeros((4, 3, 2)), GEOM)
    assert batch.shape == (4, 3, 6)


def test_sim_config_timing():
    assert SimConfig().substeps == 7
    assert SimConfig(timestep=0.01, control_period=0.15).substeps == 15
    with pytest.raises(ValueError, match="whole number"):
        SimConfig(control_period=0.15)
    with pytest.raises(ValueError, match="whole number"):
        SimConfig(timestep=0.02, control_period=0.05)
    with pytest.raises(ValueError, match="positive"):
        SimConfig(timestep=0.0)
    with pytest.raises(ValueError, match="positive"):
        SimConfig(control_period=-0.14)
    with pytest.raises(ValueError, match="nthread"):
        SimConfig(nthread=-1)


def test_worlds_use_the_config_timestep_and_the_maze_walls():
    sim = SimConfig(timestep=0.01, control_period=0.14)
    assert maze_world(BOX_MAZE, 1, sim).opt.timestep == pytest.approx(0.01)
    assert open_world(2, sim).opt.timestep == pytest.approx(0.01)
    model = maze_world(BOX_MAZE, 3)
    wall = model.geom("wall0")
    np.testing.assert_allclose(wall.pos, [5.0, 5.0, BOX_MAZE.wall_height / 2])
    np.testing.assert_allclose(wall.size, [1.0, 1.0, BOX_MAZE.wall_height / 2])
    assert model.nu == 3 * 6
    with pytest.raises(ValueError, match="n_worlds"):
        BatchSim(model, 0, 3, SimConfig())
