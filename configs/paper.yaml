# The paper profile: every value is the paper's (or, where the paper is silent, ours for a
# 2-core CPU; see docs/decisions.md). These are also the Config defaults.
ops:
  single_agent_policy:
    config:
      maze: paper
      total_steps: 400000
      num_envs: 64
      num_steps: 64
      learning_rate: 0.001
      hidden: 128
      seed: 0
      eval_pairs: 200
      eval_seed: 20240
  single_agent_policy_held_out_success:   # asset check
    config:
      min_success: 0.9
  trajectories:
    config:
      n_trajectories: 2800
      horizon: 176
      batch: 256
      corner_share: 0.25
      stochastic: true
      wall_safe_only: false
      max_failure_share: 0.5
      seed: 0
  diffusion_checkpoint:
    config:
      n_steps: 256
      schedule: cosine
      prediction: sample
      knots: 32
      end_weight: 10.0
      arrive_at_rest: false
      line_residual: false
      smoothing: 300.0
      dim: 32
      dim_mults: [1, 2, 4]
      epochs: 100
      batch_size: 32
      learning_rate: 0.001
      ema_decay: 0.99
      seed: 0
      maze: paper
      eval_pairs: 400             # the plan-quality check's pairs, from a seed no tuning used
      eval_seed: 20261218
  diffusion_checkpoint_plan_quality:   # asset check: held-out trips sampled with the wall levers
    config:
      maze: paper
      pairs: 400
      seed: 20261218
      wall_safety:
        clearance_scale: 0.003
        clearance_margin: 0.5
        clearance_cap: 0.0        # 0: uncapped
        window: 0.25
        max_gradient: 0.0         # 0: no clip
        smooth_shift: false
        projection_window: 0.0
        candidates: 1
        attempts: 4
        max_route_ratio: 0.0      # 0: no bound
      min_wall_safe: 0.98
      min_within_limits: 0.98
      max_wall_contact: 0.05
      max_step_factor: 1.5
      max_step_ratio: 3.0
  mappo_critic:
    config:
      total_steps: 2000000
      num_envs: 64
      num_steps: 64
      update_epochs: 4
      learning_rate: 0.001
      hidden: 128
      clip_separately: true       # false: one clip, where the critic's gradient dwarfs the actor's
      norm_adv_per_group: false
      target_distance_min: 2.0
      target_distance_max: 35.0
      spawn_spread_min: 0.0
      spawn_spread_max: 1.5
      proximity_radius: 0.75
      max_steps: 200
      seed: 0
      eval_episodes: 128
      eval_seed: 20250
      critic: set                 # any team size; `joint` is the paper's 4-robot layout
      team_sizes: [2, 3, 4, 6, 8, 12, 16]
      neighbours: 3
      set_hidden: 128
      eval_team_sizes: [8, 16]
      warmup_share: 0.75          # 0: every size from the start, and the team stands still
      warmup_team_sizes: [4]
  mappo_critic_formation_error:   # asset check: a team that stands still in formation fails on
    config:                       # its goal distance (docs/decisions.md, "MAPPO's team")
      max_formation_error: 1.0
      max_goal_distance: 3.0
  guided_plans:
    config:
      scenarios: [paper, team8, team16]
      methods: [baseline, guided, guided_clearance, collision_cost, prioritized, retimed, profiled,
        collision_cost_profiled, guided_profiled]
      repeats: 10                 # the paper's paired repeats, for R_agent and R_obs
      success_repeats: 50         # the collision-free rate of success_methods is over 50 plans
      success_methods: [collision_cost, collision_cost_profiled, guided_profiled]
      attempts: 3                 # a plan that is not collision-free is sampled again, 3 in all
      sampling_steps: 0           # 0: every one of the model's 256 steps, as the paper samples
      retried_methods: [collision_cost_profiled]   # the best method (docs/decisions.md)
      guidance_scale: 0.005      # chosen by `make sweep` on ring, convoy, convoy8, convoy16
      guidance_window: 0.25
      max_gradient: 0.0
      guidance_space: clean
      ascent_steps: 4
      clearance_scale: 0.001
      clearance_margin: 0.5
      separation_scale: 0.001     # this and the next two chosen on convoy16 (docs/decisions.md)
      separation_margin: 0.7
      separation_clearance_scale: 0.003
      place_scale: 0.003          # chosen on block16 and convoy16 (docs/decisions.md)
      place_margin: 0.8
      retiming_separation: 0.7    # rho_agent 0.508 plus room for the cars' tracking error
      retiming_margin: 0.05
      retiming_max_step: 0.42
      retiming_max_speedup: 2.0
      retiming_restarts: 12
      seed: 0
  metric_table_guidance_reduces_interference:   # asset check
    config:
      min_reduction: 13.6
      methods: [guided, guided_clearance]
      outside_noise: true
  metric_table_strict_success:   # asset check: the best method's share of plans passing the strict criterion
    config:
      min_success: {paper: 0.95, team8: 0.95, team16: 0.9}
      default_min_success: 0.95
      methods: [collision_cost_profiled]
  executed_plans:
    config:
      lookahead_min: 0.6
      lookahead_time: 0.25
      speed_gain: 2.0
      search_window: 40
      goal_radius: 0.5
      flip_up_z: 0.5
      nthread: 0
      gif_stride: 2
      gif_scenario: team16
      gif_method: collision_cost_profiled
  executed_plans_tracking_error:   # asset check
    config:
      max_mean_error: 0.3
      methods: [collision_cost_profiled]
  executed_plans_goal_reach:   # asset check
    config:
      min_share: 0.95
      methods: [collision_cost_profiled]
  executed_plans_clean_runs:   # asset check: joint runs with no contact, every car at its goal
    config:
      min_share: 0.95
      methods: [collision_cost_profiled]
