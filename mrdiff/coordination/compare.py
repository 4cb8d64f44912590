"""A problem set planned by our model planner and the classical grid planner side by side:
the plans as a table, each joint plan's verdict by the strict criterion, and the summary."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from mrdiff.coordination.grid_planner import GridPlannerConfig, plan_on_grid
from mrdiff.coordination.per_robot import JointPlan, ModelPlannerConfig, plan_with_model
from mrdiff.diffusion.model import TrajectoryDiffusion
from mrdiff.evaluation.stats import wilson_interval
from mrdiff.evaluation.success import FAILURE_REASONS, SuccessCriterion, joint_success
from mrdiff.maze import Maze

__all__ = [
    "PLANNERS",
    "plan_side_by_side",
    "plan_rows",
    "judge_plans",
    "problem_summary",
    "car_plan_table",
]

PLANNERS = ("model", "grid")


def plan_side_by_side(
    model: TrajectoryDiffusion,
    problems: list,
    maze: Maze,
    model_config: ModelPlannerConfig,
    grid_config: GridPlannerConfig,
    *,
    seed: int = 0,
    horizon: int | None = None,
) -> pd.DataFrame:
    """The plans of problems (scenarios of per-robot problems: their name, starts() and
    goals()), one row per (problem, planner, agent, t) with x, y, the goal, and the joint
    plan's seconds, rounds and robots on the maze's shortest route (routed_robots); a
    planner that found no plan has one row per agent at t = 0 with x, y NaN. Problem k of
    the model planner draws its noise from (seed, k). Both planners' plans have `horizon`
    states (None: the model's)."""
    horizon = horizon or model.horizon
    model_config = dataclasses.replace(model_config, timing_horizon=horizon)
    rows = []
    for index, problem in enumerate(problems):
        starts, goals = problem.starts(), problem.goals()
        results: dict[str, JointPlan] = {
            "model": plan_with_model(
                model, starts, goals, maze, model_config, seed=_seed(seed, index)
            ),
            "grid": plan_on_grid(starts, goals, maze, horizon, grid_config),
        }
        for planner, result in results.items():
            rows.append(plan_rows(problem.name, planner, result, goals))
    return pd.concat(rows, ignore_index=True)


def plan_rows(problem: str, planner: str, result: JointPlan, goals: np.ndarray) -> pd.DataFrame:
    """One planner's joint plan of one problem as `plan_side_by_side`'s rows (a plan that
    was not found: one row per robot at t = 0 with x, y NaN)."""
    positions = result.positions
    if positions is None:
        positions = np.full((len(goals), 1, 2), np.nan)
    n, steps, _ = positions.shape
    return pd.DataFrame(
        {
            "problem": problem,
            "planner": planner,
            "agent": np.repeat(np.arange(n), steps).astype(np.int16),
            "t": np.tile(np.arange(steps), n).astype(np.int16),
            "x": positions[..., 0].ravel(),
            "y": positions[..., 1].ravel(),
            "goal_x": np.repeat(goals[:, 0], steps),
            "goal_y": np.repeat(goals[:, 1], steps),
            "seconds": result.seconds,
            "rounds": result.rounds,
            "routed_robots": len(result.routed),
        }
    )


def judge_plans(
    plans: pd.DataFrame, maze: Maze, criterion: SuccessCriterion | None = None
) -> pd.DataFrame:
    """One row per (problem, planner): the criterion's verdict on `plan_side_by_side`'s
    plans (a missing plan fails by time), with n_robots, seconds, rounds and routed_robots."""
    rows = []
    ordered = plans.sort_values(["problem", "planner", "agent", "t"], kind="stable")
    for (problem, planner), group in ordered.groupby(["problem", "planner"], sort=False):
        n, horizon = group.agent.nunique(), group.t.nunique()
        positions = group[["x", "y"]].to_numpy(float).reshape(n, horizon, 2)
        goals = group[group.t == 0][["goal_x", "goal_y"]].to_numpy(float)
        seconds = float(group.seconds.iloc[0])
        if np.isnan(positions).any():
            verdict = {"success": False, "failure": "time"}
        else:
            verdict = joint_success(positions, goals, maze, seconds=seconds, criterion=criterion)
        rows.append(
            {
                "problem": problem,
                "planner": planner,
                "n_robots": n,
                "seconds": seconds,
                "rounds": int(group.rounds.iloc[0]),
                # A plan table stored before the routes has no such column, and no routes.
                "routed_robots": int(group.routed_robots.iloc[0])
                if "routed_robots" in group
                else 0,
                **verdict,
            }
        )
    return pd.DataFrame(rows)


def car_plan_table(plans: pd.DataFrame, maze: str) -> pd.DataFrame:
    """`plan_side_by_side`'s plans that exist as an execution plan table (scenario: the
    problem, method: the planner, repeat 0)."""
    found = plans.groupby(["problem", "planner"]).x.transform(lambda x: x.notna().all())
    return (
        plans[found.astype(bool)]
        .rename(columns={"problem": "scenario", "planner": "method"})
        .assign(repeat=0, maze=maze)
    )


def problem_summary(verdicts: pd.DataFrame) -> pd.DataFrame:
    """Per planner: successes over problems with the 95 % Wilson interval, failures by
    reason, the median seconds to a successful plan, the median seconds over all, the
    robots that drove the maze's shortest route instead of a planned path, and,
    where the verdicts carry the cars' runs (`clean`), the share of clean car runs over all
    problems (a problem without a plan counts as not clean)."""
    rows = []
    for planner, group in verdicts.groupby("planner", sort=False):
        wins = group[group.success.astype(bool)]
        low, high = wilson_interval(len(wins), len(group))
        rows.append(
            {
                "planner": planner,
                "problems": len(group),
                "success": len(wins) / len(group),
                "success_low": low,
                "success_high": high,
                **{f"failed_{r}": int((group.failure == r).sum()) for r in FAILURE_REASONS},
                "median_seconds_to_success": float(wins.seconds.median())
                if len(wins)
                else float("nan"),
                "median_seconds": float(group.seconds.median()),
                "routed_robots": int(group.routed_robots.sum()),
            }
        )
        if "clean" in group:
            clean = int(group.clean.fillna(False).astype(bool).sum())
            low, high = wilson_interval(clean, len(group))
            rows[-1] |= {"cars_clean": clean / len(group), "cars_low": low, "cars_high": high}
            rows[-1] |= {"car_contact_share": float(group.car_contact_share.mean())}
            rows[-1] |= {"wall_contact_share": float(group.wall_contact_share.mean())}
    return pd.DataFrame(rows)


def _seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])
