"""Where the interference of the latest guided_plans can come from: travel against rest.

For every (scenario, method) of the latest `guided_plans` materialisation (run `make run`
first) it reports, over repeats and robots:
  arrival step   the first step within the goal radius (0.5 m) of the robot's goal;
  moving share   arrival / H: the most R_agent could reach if robots interfered only while
                 travelling (once arrived, robots rest at their goals, the scenario's
                 offsets apart, so no pair is within rho_agent there);
  travel gap     the mean distance to the nearest other robot while travelling;
  R_agent        the metric itself, as metric_table computes it (`evaluate_plans`).
Prints a table and, last, one JSON line.

Run (after make run): MRDIFF_HOME=.mrdiff DAGSTER_HOME=.mrdiff/dagster \\
     .venv/bin/python -m benchmarks.studies.interference_anatomy
"""

from __future__ import annotations

import json

import numpy as np

from benchmarks.common import stored
from mrdiff.evaluation.metrics import nearest_neighbour_distance
from mrdiff.evaluation.plans import evaluate_plans, joint_positions

GOAL_RADIUS = 0.5


def anatomy(positions: np.ndarray) -> dict[str, np.ndarray]:
    """Per robot of one joint plan [N, H, 2]: arrival step and mean travel gap (m)."""
    horizon = positions.shape[1]
    to_goal = np.linalg.norm(positions - positions[:, -1:], axis=-1)  # the last state is the goal
    arrival = np.argmax(to_goal < GOAL_RADIUS, axis=1)
    nearest = nearest_neighbour_distance(positions)
    travel_gap = np.array([nearest[i, : max(a, 1)].mean() for i, a in enumerate(arrival)])
    return {"arrival": arrival, "travel_gap": travel_gap, "horizon": horizon}


def main() -> None:
    plans = stored("guided_plans")
    r_agent = evaluate_plans(plans).groupby(["scenario", "method"]).r_agent.mean()
    rows: dict[tuple[str, str], dict[str, list]] = {}
    for (scenario, method, _repeat), positions in joint_positions(plans).items():
        one = anatomy(positions)
        row = rows.setdefault((scenario, method), {"arrival": [], "gap": []})
        row["arrival"] += one["arrival"].tolist()
        row["gap"] += one["travel_gap"].tolist()
        row["horizon"] = one["horizon"]
    out = []
    print("scenario  method            arrival (p10-p90)   moving share %  travel gap m  R_agent %")
    for (scenario, method), row in rows.items():
        arrival = np.asarray(row["arrival"])
        result = {
            "scenario": scenario,
            "method": method,
            "arrival_median": float(np.median(arrival)),
            "arrival_p10": float(np.percentile(arrival, 10)),
            "arrival_p90": float(np.percentile(arrival, 90)),
            "moving_share": float(100 * arrival.mean() / row["horizon"]),
            "travel_gap_m": float(np.mean(row["gap"])),
            "r_agent": float(r_agent[(scenario, method)]),
        }
        out.append(result)
        print(
            f"{scenario:<9} {method:<17} {result['arrival_median']:5.0f} "
            f"({result['arrival_p10']:.0f}-{result['arrival_p90']:.0f})"
            f"        {result['moving_share']:5.1f}        {result['travel_gap_m']:5.2f}"
            f"        {result['r_agent']:5.1f}"
        )
    print(json.dumps({"rows": out}))


if __name__ == "__main__":
    main()
