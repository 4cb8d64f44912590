"""Definitions of the mrdiff code location.

The stages (single_agent_policy, trajectories, diffusion_checkpoint, mappo_critic,
guided_plans, metric_table) are added here as their assets land; until then the code
location loads and holds no assets.
"""

import dagster as dg

defs = dg.Definitions(assets=[])
