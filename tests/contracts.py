"""The data contracts of docs/architecture.md, "Data contracts", that several tests check
against."""

# The asset keys, in topological order.
ASSETS = [
    "single_agent_policy",
    "trajectories",
    "diffusion_checkpoint",
    "mappo_critic",
    "guided_plans",
    "metric_table",
    "executed_plans",
    "execution_table",
]
# asset -> its upstream assets: the designed lineage.
LINEAGE = {
    "single_agent_policy": set(),
    "trajectories": {"single_agent_policy"},
    "diffusion_checkpoint": {"trajectories"},
    "mappo_critic": set(),
    "guided_plans": {"diffusion_checkpoint", "mappo_critic"},
    "metric_table": {"guided_plans"},
    "executed_plans": {"guided_plans"},
    "execution_table": {"executed_plans", "metric_table"},
}
