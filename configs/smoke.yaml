# The smoke profile: the whole pipeline in a couple of minutes, same code paths.
ops:
  single_agent_policy:
    config:
      ppo:
        total_steps: 150000
      eval_pairs: 50
  single_agent_policy_held_out_success:   # asset check
    config:
      min_success: 0.5
  trajectories:
    config:
      n_trajectories: 128
      batch: 128
  diffusion_checkpoint:
    config:
      epochs: 2
      eval_pairs: 16
  diffusion_checkpoint_plan_quality:   # asset check: two epochs make rough plans
    config:
      pairs: 16                 # as eval_pairs: the smoke model plans roughly
      min_wall_safe: 0.0
      min_within_limits: 0.0
      max_wall_contact: 1.0
      max_step_factor: 1000.0
      max_step_ratio: 1000000.0
  mappo_critic:
    config:
      ppo:
        total_steps: 196608
      num_envs: 32
      eval_episodes: 16
  mappo_critic_formation_error:   # asset check: the smoke profile's short MAPPO training is
    config:                         # far from formation, by an amount that varies by machine
      max_formation_error: 100.0
      max_goal_distance: 100.0
  guided_plans:
    config:
      repeats: 2
      success_repeats: 3
      sampling_steps: 32        # respaced from the model's 256: the paper's full chain is 8x longer
      retiming:
        restarts: 2
  metric_table_guidance_reduces_interference:   # asset check: smoke models are rough
    config:
      min_reduction: -100.0
      outside_noise: false
  metric_table_strict_success:   # asset check: smoke plans jump, few pass the criterion
    config:
      min_success: {}
      default_min_success: 0.0
  executed_plans:
    config:
      gif_stride: 4
  executed_plans_tracking_error:   # asset check: two-epoch plans jump, the cars cannot follow
    config:
      max_mean_error: 100.0
  executed_plans_goal_reach:   # asset check
    config:
      min_share: 0.0
  executed_plans_clean_runs:   # asset check
    config:
      min_share: 0.0
