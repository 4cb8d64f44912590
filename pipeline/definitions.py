"""Definitions of the mrdiff code location: the assets, their checks and resources.

Asset values live in the versioned store (pipeline/storage.py); every materialisation
opens one MLflow run (pipeline/tracking.py) and is cached by its inputs (pipeline/stage.py).
"""

import dagster as dg

from pipeline.assets.coordination import mappo_critic, mappo_formation_error
from pipeline.assets.diffusion import diffusion_checkpoint, diffusion_plan_quality
from pipeline.assets.execution import (
    executed_clean_runs,
    executed_goal_reach,
    executed_plans,
    executed_tracking_error,
    execution_table,
)
from pipeline.assets.planning import (
    guidance_reduces_interference,
    guided_plans,
    metric_table,
    strict_success_plans,
)
from pipeline.assets.single_agent import (
    policy_held_out_success,
    single_agent_policy,
    trajectories,
    trajectories_valid,
)
from pipeline.storage import VersionedIOManager
from pipeline.tracking import MlflowTracking

defs = dg.Definitions(
    assets=[
        single_agent_policy,
        trajectories,
        diffusion_checkpoint,
        mappo_critic,
        guided_plans,
        metric_table,
        executed_plans,
        execution_table,
    ],
    asset_checks=[
        policy_held_out_success,
        trajectories_valid,
        diffusion_plan_quality,
        mappo_formation_error,
        guidance_reduces_interference,
        strict_success_plans,
        executed_tracking_error,
        executed_goal_reach,
        executed_clean_runs,
    ],
    resources={"mlflow": MlflowTracking(), "io_manager": VersionedIOManager()},
    # Every stage already uses both cores of the target machine (simulator thread pool,
    # torch), and a step process costs ~5 s of imports: run the steps in one process.
    executor=dg.in_process_executor,
)
