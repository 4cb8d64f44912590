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
      max_failure_share: 0.5
      seed: 0
