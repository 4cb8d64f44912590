"""Executing joint plans: every robot's plan driven by its car in one MuJoCo world per joint
plan, with the plan's maze, and the execution metrics.

All (scenario, method, repeat) joint plans that share a maze, a robot count and a horizon run
as the worlds of one `mujoco.batch.Batch`; each car follows its plan with the pure-pursuit
follower (mrdiff/sim/follow.py) at the car's control period, plan state t being due at
t * control_period. Contacts are read from MuJoCo's contact list by one contact sensor per
car and kind (mrdiff/sim/worlds.py), at every physics substep: timestep t >= 1 counts a
contact when one occurred during the control period that ends at t.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import pandas as pd
from scipy import stats

from mrdiff.bounds import Ge, Le, Positive
from mrdiff.evaluation.metrics import interference
from mrdiff.maze import Maze, load_maze
from mrdiff.sim.batch import BatchSim
from mrdiff.sim.car import SimConfig, action_to_ctrl
from mrdiff.sim.follow import FollowerConfig, PurePursuit, plan_headings
from mrdiff.sim.worlds import CONTACT_SENSORS, car_prefix, maze_world

__all__ = [
    "ExecutionConfig",
    "PlanTableError",
    "REQUIRED_COLUMNS",
    "check_plan_table",
    "execute_plans",
    "execution_metrics",
    "execution_summary",
    "ContactSim",
    "paired_delta",
    "drive_single_plans",
    "joint_runs",
]

REQUIRED_COLUMNS = ("scenario", "maze", "method", "repeat", "agent", "t", "x", "y")
KEYS = ["scenario", "method", "repeat"]


class PlanTableError(ValueError):
    """A plan table that cannot be executed; the message says which rows and why."""


@dataclass(frozen=True)
class ExecutionConfig:
    """The executed_plans stage; defaults are the paper profile."""

    follower: FollowerConfig = field(default_factory=FollowerConfig)
    """The pure-pursuit follower that drives each car along its plan."""
    sim: SimConfig = field(default_factory=SimConfig)
    """The car's timing: its control period is the plans' timestep."""
    goal_radius: Positive = 0.5
    """A robot has reached its goal when it ends this close to it (m)."""
    flip_up_z: Annotated[float, Ge(-1), Le(1)] = 0.5
    """A car is flipped once its chassis' up axis has a world-z component below this (60 deg)."""

    def __post_init__(self) -> None:
        if self.goal_radius <= 0:
            raise ValueError(f"goal_radius must be > 0, got {self.goal_radius}")
        if not -1 <= self.flip_up_z <= 1:
            raise ValueError(f"flip_up_z must be in [-1, 1], got {self.flip_up_z}")


def check_plan_table(plans: pd.DataFrame) -> None:
    """Raise PlanTableError unless every joint plan is complete and finite."""
    missing = [c for c in REQUIRED_COLUMNS if c not in plans.columns]
    if missing:
        raise PlanTableError(
            f"the plan table lacks columns {missing}; executing needs {list(REQUIRED_COLUMNS)} "
            f"(it has {list(plans.columns)})"
        )
    if plans.empty:
        raise PlanTableError("the plan table has no rows")
    xy = plans[["x", "y"]].to_numpy(float)
    bad = ~np.isfinite(xy).all(axis=1)
    if bad.any():
        row = plans[bad].iloc[0]
        raise PlanTableError(
            f"{int(bad.sum())} plan states are not finite (NaN or inf), the first at scenario "
            f"{row['scenario']!r}, method {row['method']!r}, repeat {row['repeat']}, agent "
            f"{row['agent']}, t {row['t']}: x = {row['x']}, y = {row['y']}"
        )
    for key, group in plans.groupby(KEYS, sort=False):
        n, horizon = group.agent.nunique(), group.t.nunique()
        ts = np.sort(group.t.unique())
        if len(group) != n * horizon or not np.array_equal(ts, np.arange(horizon)) or horizon < 2:
            raise PlanTableError(
                f"joint plan {dict(zip(KEYS, key, strict=True))} is not one row per agent and "
                f"t = 0..H-1 with H >= 2: {len(group)} rows, {n} agents, "
                f"t in {ts.min()}..{ts.max()}"
            )
        if group.maze.nunique() != 1:
            raise PlanTableError(f"joint plan {key} names several mazes {set(group.maze)}")


class ContactSim(BatchSim):
    """A BatchSim whose step also reports, per car, whether it touched another car or a wall
    at any physics substep (the world needs maze_world(..., contact_sensors=True))."""

    def __init__(self, model, n_worlds: int, n_cars: int, sim: SimConfig):
        super().__init__(model, n_worlds, n_cars, sim)
        self._sensor_adr = np.array(
            [
                [model.sensor(f"{car_prefix(i)}{kind}_contact").adr[0] for kind in CONTACT_SENSORS]
                for i in range(n_cars)
            ]
        )  # [n_cars, kinds]
        self.sensordata = self.batch.bind("sensordata")

    def contacts_now(self) -> np.ndarray:
        """[n_worlds, n_cars, kinds] bool: contacts of the last computed state."""
        return self.sensordata[:, self._sensor_adr] > 0

    def step_contacts(self, actions: np.ndarray) -> np.ndarray:
        """Apply actions [n_worlds, n_cars, 2] for one control period; [n_worlds, n_cars,
        kinds] bool: a contact at any substep of it (kinds in CONTACT_SENSORS' order)."""
        ctrl = action_to_ctrl(actions, self.geometry)
        self.ctrl[:, self._ctrl_adr.ravel()] = ctrl.reshape(self.n_worlds, -1)
        # rollout records after every substep (derived fields of the state before it).
        record = self.batch.rollout(self.sim.substeps, record=("sensordata",))["sensordata"]
        return (record[:, :, self._sensor_adr] > 0).any(axis=1)

    def up_z(self) -> np.ndarray:
        """[n_worlds, n_cars]: world-z component of each chassis' up axis (1 upright)."""
        adr = self._qpos_adr
        qx, qy = self.qpos[:, adr + 4], self.qpos[:, adr + 5]
        return 1 - 2 * (qx * qx + qy * qy)


def _joint_plans(plans: pd.DataFrame):
    """(keys, positions [N, H, 2], goals [N, 2], maze name) per joint plan, in table order."""
    ordered = plans.sort_values([*KEYS, "agent", "t"])
    for key, group in ordered.groupby(KEYS, sort=False):
        n, horizon = group.agent.nunique(), group.t.nunique()
        positions = group[["x", "y"]].to_numpy(float).reshape(n, horizon, 2)
        if {"goal_x", "goal_y"} <= set(group.columns):
            goals = group[group.t == 0][["goal_x", "goal_y"]].to_numpy(float)
        else:
            goals = positions[:, -1]
        yield key, positions, goals, group.maze.iloc[0]


def execute_plans(
    plans: pd.DataFrame, config: ExecutionConfig | None = None, mazes: dict[str, Maze] | None = None
) -> pd.DataFrame:
    """executed_plans: one row per (scenario, method, repeat, agent, t) with the executed
    pose, the plan's position, the tracking error, the contacts (during the control period
    ending at t), whether the car has flipped by t and whether it is within goal_radius of
    its goal (the plan's goal_x, goal_y, else its last state)."""
    config = config or ExecutionConfig()
    check_plan_table(plans)
    mazes = dict(mazes or {})
    batches: dict[tuple, list] = {}
    for key, positions, goals, maze_name in _joint_plans(plans):
        batches.setdefault((maze_name, *positions.shape[:2]), []).append((key, positions, goals))
    frames = []
    for (maze_name, n_cars, horizon), runs in batches.items():
        if maze_name not in mazes:
            mazes[maze_name] = load_maze(maze_name)
        maze = mazes[maze_name]
        frames.append(_execute_batch(maze, maze_name, n_cars, horizon, runs, config))
    return pd.concat(frames, ignore_index=True)


def _execute_batch(maze: Maze, maze_name: str, n_cars: int, horizon: int, runs, config):
    worlds = len(runs)
    reference = np.stack([r[1] for r in runs])  # [W, N, H, 2]
    flat = reference.reshape(worlds * n_cars, horizon, 2)
    sim = ContactSim(
        maze_world(maze, n_cars, config.sim, contact_sensors=True), worlds, n_cars, config.sim
    )
    headings = plan_headings(flat, config.follower.start_heading_distance)
    headings = headings.reshape(worlds, n_cars)
    sim.reset(np.arange(worlds), np.concatenate([reference[:, :, 0], headings[..., None]], -1))
    follower = PurePursuit(flat, config.sim.control_period, sim.geometry, config.follower)
    states = np.empty((horizon, worlds, n_cars, 5))
    contacts = np.zeros((horizon, worlds, n_cars, len(CONTACT_SENSORS)), dtype=bool)
    up = np.empty((horizon, worlds, n_cars))
    states[0], contacts[0], up[0] = sim.states(), sim.contacts_now(), sim.up_z()
    for k in range(horizon - 1):
        actions = follower.actions(k, states[k].reshape(worlds * n_cars, 5))
        contacts[k + 1] = sim.step_contacts(actions.reshape(worlds, n_cars, 2))
        states[k + 1], up[k + 1] = sim.states(), sim.up_z()
    errors = sim.errors()
    # rollout stops a world whose warning counters rise: its later states would be frozen.
    warned = np.flatnonzero(np.asarray(sim.batch.warning)[..., 1].sum(axis=1) > 0)
    if errors or len(warned):
        raise RuntimeError(
            f"MuJoCo failed while executing plans in maze {maze_name!r}: errors {errors}, "
            f"warnings in the worlds of joint plans {[runs[i][0] for i in warned]}"
        )
    flipped = np.maximum.accumulate(up < config.flip_up_z, axis=0)
    # [H, W, N, ...] -> rows ordered (world, agent, t)
    order = (1, 2, 0)
    xy = states[..., :2].transpose(1, 2, 0, 3).reshape(-1, 2)
    goals = np.stack([r[2] for r in runs])  # [W, N, 2]
    keys = pd.DataFrame([r[0] for r in runs], columns=KEYS)
    frame = pd.DataFrame(
        {
            "scenario": np.repeat(keys.scenario.to_numpy(), n_cars * horizon),
            "maze": maze_name,
            "method": np.repeat(keys.method.to_numpy(), n_cars * horizon),
            "repeat": np.repeat(keys.repeat.to_numpy(), n_cars * horizon).astype(np.int16),
            "agent": np.tile(np.repeat(np.arange(n_cars), horizon), worlds).astype(np.int16),
            "t": np.tile(np.arange(horizon), worlds * n_cars).astype(np.int16),
            "x": xy[:, 0].astype(np.float32),
            "y": xy[:, 1].astype(np.float32),
            "yaw": states[..., 2].transpose(order).ravel().astype(np.float32),
            "plan_x": flat[..., 0].ravel().astype(np.float32),
            "plan_y": flat[..., 1].ravel().astype(np.float32),
            "goal_x": np.repeat(goals[..., 0].ravel(), horizon).astype(np.float32),
            "goal_y": np.repeat(goals[..., 1].ravel(), horizon).astype(np.float32),
            "tracking_error_m": np.linalg.norm(xy - flat.reshape(-1, 2), axis=-1).astype(
                np.float32
            ),
            "car_contact": contacts[..., 0].transpose(order).ravel(),
            "wall_contact": contacts[..., 1].transpose(order).ravel(),
            "flipped": flipped.transpose(order).ravel(),
        }
    )
    goal_xy = frame[["goal_x", "goal_y"]].to_numpy(float)
    frame["at_goal"] = np.linalg.norm(xy - goal_xy, axis=-1) < config.goal_radius
    return frame


def drive_single_plans(
    positions: np.ndarray,
    goals: np.ndarray,
    maze: str,
    config: ExecutionConfig | None = None,
) -> dict[str, np.ndarray]:
    """Each single-robot plan [B, H, 2] driven by its own car in `maze` (a shipped name or a
    path): per plan, whether the car touched a wall at any time, ended within goal_radius
    of its goal [B, 2], and flipped; its largest tracking error (m). `clean`: no wall
    contact at any time, not flipped, at the goal at the end."""
    positions = np.asarray(positions, dtype=float)
    b, horizon = positions.shape[:2]
    table = pd.DataFrame(
        {
            "scenario": "single",
            "maze": maze,
            "method": "plan",
            "repeat": np.repeat(np.arange(b), horizon),
            "agent": 0,
            "t": np.tile(np.arange(horizon), b),
            "x": positions[..., 0].ravel(),
            "y": positions[..., 1].ravel(),
            "goal_x": np.repeat(np.asarray(goals, dtype=float)[:, 0], horizon),
            "goal_y": np.repeat(np.asarray(goals, dtype=float)[:, 1], horizon),
        }
    )
    runs = execute_plans(table, config).sort_values(["repeat", "t"])
    grouped = runs.groupby("repeat", sort=True)
    wall = grouped.wall_contact.any().to_numpy()
    flipped = grouped.flipped.any().to_numpy()
    at_goal = grouped.at_goal.last().to_numpy()
    return {
        "wall_contact": wall,
        "at_goal": at_goal,
        "flipped": flipped,
        "tracking_error_max_m": grouped.tracking_error_m.max().to_numpy(),
        "clean": ~wall & ~flipped & at_goal,
    }


def execution_metrics(executed: pd.DataFrame, mazes: dict[str, Maze] | None = None) -> pd.DataFrame:
    """One row per (scenario, method, repeat) of an executed_plans table: R_agent, R_obs and
    the rest of metrics.interference on the executed positions; in percent of robot-timesteps
    the car-car and the car-wall contacts (as R_agent counts timesteps); in percent of robots
    those at their goal at the last timestep; the mean and max tracking error (m) and the
    number of cars flipped at any time."""
    mazes = dict(mazes or {})
    rows = []
    ordered = executed.sort_values([*KEYS, "agent", "t"])
    for key, group in ordered.groupby(KEYS, sort=False):
        n, horizon = group.agent.nunique(), group.t.nunique()
        maze_name = group.maze.iloc[0]
        if maze_name not in mazes:
            mazes[maze_name] = load_maze(maze_name)
        maze = mazes[maze_name]
        positions = group[["x", "y"]].to_numpy(float).reshape(n, horizon, 2)
        goals = group[["goal_x", "goal_y"]].to_numpy(float).reshape(n, horizon, 2)[:, 0]
        error = group.tracking_error_m.to_numpy(float)
        rows.append(
            {
                **dict(zip(KEYS, key, strict=True)),
                **interference(positions, goals, maze),
                "car_contact_pct": 100 * float(group.car_contact.mean()),
                "wall_contact_pct": 100 * float(group.wall_contact.mean()),
                "goal_reach_pct": 100 * float(group[group.t == horizon - 1].at_goal.mean()),
                "tracking_error_mean_m": float(error.mean()),
                "tracking_error_max_m": float(error.max()),
                "flipped_cars": int(group.groupby("agent").flipped.any().sum()),
            }
        )
    frame = pd.DataFrame(rows)
    frame["repeat"] = frame["repeat"].astype(int)
    return frame


SUMMARY_COLUMNS = (
    "r_agent_planned",
    "r_agent",
    "r_obs_planned",
    "r_obs",
    "car_contact_pct",
    "wall_contact_pct",
    "goal_reach_pct",
    "tracking_error_mean_m",
    "tracking_error_max_m",
    "flipped_cars",
)


def paired_delta(values: pd.Series, reference: pd.Series, level: float = 0.95):
    """Mean of the per-repeat differences values - reference (aligned on their index) and
    the half-width of its Student-t confidence interval; NaN half-width for one pair."""
    diff = (values - reference).dropna()
    if len(diff) == 0:
        return float("nan"), float("nan")
    if len(diff) < 2:
        return float(diff.mean()), float("nan")
    half = stats.t.ppf(0.5 + level / 2, len(diff) - 1) * diff.std(ddof=1) / np.sqrt(len(diff))
    return float(diff.mean()), float(half)


def execution_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Mean and std per (scenario, method) of the execution table (planned rates beside the
    executed ones), with each method's paired difference to the baseline in car-contact
    share and executed R_agent (mean over repeats and its 95 % t interval)."""
    columns = [c for c in SUMMARY_COLUMNS if c in table.columns]
    summary = table.groupby(["scenario", "method"])[columns].agg(["mean", "std"])
    summary.columns = [f"{c}_{stat}" for c, stat in summary.columns]
    summary = summary.reset_index()
    indexed = table.set_index(["scenario", "method", "repeat"])
    for column in ("car_contact_pct", "r_agent"):
        deltas, halves = [], []
        for row in summary.itertuples():
            if (row.scenario, "baseline") not in indexed.index.droplevel("repeat"):
                deltas.append(float("nan"))
                halves.append(float("nan"))
                continue
            values = indexed.loc[(row.scenario, row.method), column]
            reference = indexed.loc[(row.scenario, "baseline"), column]
            delta, half = paired_delta(values, reference)
            deltas.append(delta)
            halves.append(half)
        summary[f"{column}_delta"] = deltas
        summary[f"{column}_delta_ci95"] = halves
    return summary


def joint_runs(
    plans: pd.DataFrame,
    config: ExecutionConfig | None = None,
    *,
    settle_seconds: float = 3.0,
    rest_speed: float = 0.1,
) -> pd.DataFrame:
    """Each joint plan of a plan table driven by its cars, judged as a car team needs: one
    row per (scenario, method, repeat) with `clean` (no car-car and no car-wall contact at
    any time, every car within goal_radius of its goal and at rest, under rest_speed m/s,
    settle_seconds after the horizon; the plan's last state is held that long), the share of
    robot-timesteps in car-car and car-wall contact, and the cars not at rest at their goal."""
    config = config or ExecutionConfig()
    period = config.sim.control_period
    extra = int(round(settle_seconds / period))
    held = []
    for _, group in plans.groupby(KEYS + ["agent"], sort=False):
        last = group[group.t == group.t.max()]
        tail = pd.concat([last] * extra, ignore_index=True)
        tail["t"] = group.t.max() + 1 + np.arange(extra)
        held.append(pd.concat([group, tail], ignore_index=True))
    executed = execute_plans(pd.concat(held, ignore_index=True), config)
    return judge_runs(executed, rest_speed=rest_speed, period=period)


def judge_runs(
    executed: pd.DataFrame, *, rest_speed: float | None = None, period: float | None = None
) -> pd.DataFrame:
    """One row per (scenario, method, repeat) of an executed table: `clean` (no car-car and no
    car-wall contact at any time, every car at its goal at the last timestep and, given
    rest_speed, moving under it (m/s) over the last control period, `period` s), the share
    of robot-timesteps in car-car and car-wall contact, and the cars not at rest at their
    goal."""
    rows = []
    ordered = executed.sort_values([*KEYS, "agent", "t"])
    for key, group in ordered.groupby(KEYS, sort=False):
        end = group.t.max()
        settled = group[group.t == end].at_goal.to_numpy(bool)
        if rest_speed is not None:
            if period is None:
                raise ValueError("judge_runs needs the control period to judge rest_speed")
            last = group[group.t >= end - 1].sort_values(["agent", "t"])
            xy = last[["x", "y"]].to_numpy(float).reshape(-1, 2, 2)
            speed = np.linalg.norm(xy[:, 1] - xy[:, 0], axis=-1) / period
            settled = settled & (speed < rest_speed)
        car, wall = bool(group.car_contact.any()), bool(group.wall_contact.any())
        rows.append(
            {
                **dict(zip(KEYS, key, strict=True)),
                "clean": not car and not wall and bool(settled.all()),
                "car_contact_share": float(group.car_contact.mean()),
                "wall_contact_share": float(group.wall_contact.mean()),
                "unsettled_cars": int((~settled).sum()),
            }
        )
    return pd.DataFrame(rows)
