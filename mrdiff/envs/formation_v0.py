"""PettingZoo-style entry point: `formation_v0.parallel_env(n_agents=4, ...)`."""

from mrdiff.envs.formation import FormationConfig, FormationEnv

__all__ = ["parallel_env", "FormationConfig"]


def parallel_env(config: FormationConfig | None = None, **overrides) -> FormationEnv:
    """The formation ParallelEnv; keyword arguments are FormationConfig fields."""
    return FormationEnv(config, **overrides)
