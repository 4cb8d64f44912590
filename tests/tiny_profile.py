"""Run config of a tiny profile of the upstream stages (seconds each), for pipeline tests.

Untrained-quality models, so the asset checks' thresholds are lifted.
"""

TINY_OPS = {
    "single_agent_policy": {
        "config": {"ppo": {"total_steps": 40_960}, "num_envs": 32, "eval_pairs": 8}
    },
    "trajectories": {
        "config": {
            "n_trajectories": 16,
            "batch": 32,
            "corner_share": 0.0,
            "max_failure_share": 0.97,
        }
    },
    "diffusion_checkpoint": {
        "config": {"epochs": 1, "dim": 8, "n_steps": 8, "batch_size": 8, "eval_pairs": 4}
    },
    "diffusion_checkpoint_plan_quality": {
        "config": {
            "pairs": 4,
            "min_wall_safe": 0.0,
            "min_within_limits": 0.0,
            "max_wall_contact": 1.0,
            "max_step_factor": 1000.0,
            "max_step_ratio": 1e6,
        }
    },
    # Short episodes and one larger team evaluated: the evaluation episodes, not the
    # training, are most of this stage's time.
    "mappo_critic": {
        "config": {
            "ppo": {"total_steps": 3072, "num_steps": 32},
            "env": {"max_steps": 60},
            "num_envs": 8,
            "eval_episodes": 4,
            "eval_team_sizes": [8],
        }
    },
    "mappo_critic_formation_error": {
        "config": {"max_formation_error": 100.0, "max_goal_distance": 100.0}
    },
}

# TINY_OPS plus the planning and execution stages: the whole pipeline in ~25 s.
TINY_PIPELINE_OPS = {
    **TINY_OPS,
    "single_agent_policy_held_out_success": {"config": {"min_success": 0.0}},
    # The paper's three methods, the best coordination method and its MAPPO counterpart
    # (every method's planning is tested in tests/test_coordination.py); untrained plans
    # wander: no re-timing restarts.
    # Two of the three shipped scenarios: 16 robots would double the planning and the cars.
    "guided_plans": {
        "config": {
            "scenarios": ["paper", "team8"],
            "methods": [
                "baseline",
                "guided",
                "guided_clearance",
                "collision_cost_profiled",
                "guided_profiled",
            ],
            "repeats": 2,
            "success_repeats": 2,
            "retiming": {"restarts": 0},
            "attempts": 2,  # one more sample of a plan that is not collision-free
        }
    },
    "metric_table_guidance_reduces_interference": {
        "config": {"min_reduction": -100.0, "outside_noise": False}
    },
    "metric_table_strict_success": {"config": {"min_success": {}, "default_min_success": 0.0}},
    # Untrained plans jump and cross walls: the cars cannot follow them.
    "executed_plans": {"config": {"gif_stride": 25, "gif_scenario": "team8"}},
    "executed_plans_tracking_error": {"config": {"max_mean_error": 1000.0}},
    "executed_plans_goal_reach": {"config": {"min_share": 0.0}},
    "executed_plans_clean_runs": {"config": {"min_share": 0.0}},
}


def write_tiny_config(path):
    """TINY_PIPELINE_OPS as a run-config YAML file (for the CLI, GraphQL or the UI)."""
    import yaml

    path.write_text(yaml.safe_dump({"ops": TINY_PIPELINE_OPS}, sort_keys=False))
    return path


def materialize_tiny(instance, selection: list[str]) -> None:
    """The main location's assets of `selection` materialised with the tiny profile."""
    import dagster as dg

    from pipeline.definitions import defs
    from pipeline.storage import VersionedIOManager
    from pipeline.tracking import MlflowTracking

    result = dg.materialize(
        defs.assets,
        instance=instance,
        selection=selection,
        resources={"io_manager": VersionedIOManager(), "mlflow": MlflowTracking()},
        run_config={"ops": {k: v for k, v in TINY_PIPELINE_OPS.items() if k in selection}},
    )
    assert result.success
