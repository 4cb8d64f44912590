"""The per-robot problems benchmark's car runs: each planner's plans driven by the cars, one
verdict per problem, a missing plan never clean."""

import numpy as np
from corridor_plans import corridor_paths

from benchmarks.studies.per_robot_problems import clean_runs, summary
from mrdiff.coordination.per_robot import JointPlan
from mrdiff.scenarios.scenario import Scenario


def _plan(*paths) -> JointPlan:
    return JointPlan(
        positions=np.stack(paths), seconds=1.0, rounds=1, verdict={"success": True, "failure": ""}
    )


def test_clean_runs_judge_each_problems_cars_and_fail_a_missing_plan():
    lane, other, head_on = corridor_paths()  # two lanes run clean, head-on collides

    def problem(name, a, b):
        robots = ((tuple(a[0]), tuple(a[-1])), (tuple(b[0]), tuple(b[-1])))
        return Scenario(name=name, maze="paper", robots=robots)

    problems = [problem("lanes", lane, other), problem("meet", lane, head_on)]
    missing = JointPlan(
        positions=None, seconds=60.0, rounds=8, verdict={"success": False, "failure": "time"}
    )
    results = {
        "hand": [_plan(lane, other), _plan(lane, head_on)],
        "none": [missing, missing],
    }
    for heading in (0.0, 0.3):
        assert clean_runs(problems, results, heading) == {
            "hand": [True, False],
            "none": [False, False],
        }
    row = summary("two", "hand", results["hand"], {0.3: [True, False]})
    assert row["clean_runs_0.3"] == "1/2" and row["clean_0.3"] == [True, False]
    assert row["success"] == "2/2" and "clean_runs_0.0" not in row
