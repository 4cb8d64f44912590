"""The single-agent maze policy: PPO on MazeNavVecEnv, held-out evaluation, saving/loading."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from mrdiff.bounds import Count, NonNegativeInt
from mrdiff.envs.maze_nav import MazeNavConfig, MazeNavVecEnv
from mrdiff.maze import load_maze
from mrdiff.rl.ppo import ActorCritic, LogFn, PPOConfig, RowStep, train_ppo
from mrdiff.sim.car import SimConfig

__all__ = [
    "MazePolicyConfig",
    "MazeRows",
    "train_maze_policy",
    "evaluate_policy",
    "policy_from_state",
    "held_out_pairs",
]


def _paper_ppo() -> PPOConfig:
    # 400k env steps: held-out success with a margin (docs/decisions.md, "Pipeline backbone").
    return PPOConfig(total_steps=400_000)


@dataclass(frozen=True)
class MazePolicyConfig:
    """The single_agent_policy stage: task, PPO and evaluation; defaults are the paper
    profile."""

    env: MazeNavConfig = field(default_factory=MazeNavConfig)
    """The maze-navigation task: the maze, the observation and the reward."""
    ppo: PPOConfig = field(default_factory=_paper_ppo)
    """PPO hyperparameters; total_steps counts env steps (copies x steps)."""
    num_envs: Count = 64
    """Env copies stepped together during training."""
    eval_pairs: Count = 200
    """Held-out start/goal pairs for the success rate."""
    eval_seed: NonNegativeInt = 20_240
    """Seed of the held-out pairs; their goals are drawn anywhere, not from the goal pool."""

    def __post_init__(self) -> None:
        if self.num_envs < 1 or self.eval_pairs < 1:
            raise ValueError(
                f"num_envs and eval_pairs must be >= 1, got {self.num_envs}, {self.eval_pairs}"
            )


class MazeRows:
    """MazeNavVecEnv as PPO rows: one row per copy, the critic sees the observation."""

    def __init__(self, vec: MazeNavVecEnv):
        self.vec = vec
        self.num_rows = vec.num_envs
        self.obs_dim = self.critic_dim = vec.config.obs_dim
        self.act_dim = 2

    def reset(self, seed: int):
        obs, _ = self.vec.reset(seed=seed)
        return obs, obs

    def step(self, actions: np.ndarray) -> RowStep:
        obs, reward, terminated, truncated, info = self.vec.step(actions)
        episodes = []
        final = obs
        if info:
            final = info["final_obs"]
            for i in np.flatnonzero(info["_episode"]):
                episodes.append(
                    {
                        "return": info["episode_return"][i],
                        "length": info["episode_length"][i],
                        "success": bool(info["success"][i]),
                    }
                )
        return RowStep(obs, obs, reward, terminated, truncated, final, episodes)


def held_out_pairs(config: MazePolicyConfig) -> tuple[np.ndarray, np.ndarray]:
    """The fixed evaluation pairs: goals anywhere in the free space (not the training pool)."""
    env = config.env
    return env.sample_pairs(
        load_maze(env.maze), config.eval_pairs, np.random.default_rng(config.eval_seed)
    )


def evaluate_policy(
    agent: ActorCritic,
    env_config: MazeNavConfig,
    starts: np.ndarray,
    goals: np.ndarray,
    *,
    deterministic: bool = True,
    seed: int = 0,
) -> dict:
    """Run one episode from each start to its goal; success rate and mean episode length."""
    vec = MazeNavVecEnv(len(starts), env_config)
    yaws = np.random.default_rng(seed).uniform(-np.pi, np.pi, len(starts))
    obs, _ = vec.reset(seed=seed, options={"starts": starts, "goals": goals, "yaws": yaws})
    success = np.zeros(len(starts), dtype=bool)
    length = np.full(len(starts), env_config.max_steps)
    finished = np.zeros(len(starts), dtype=bool)
    for t in range(env_config.max_steps):
        with torch.no_grad():
            action = agent.act(torch.as_tensor(obs), deterministic=deterministic).numpy()
        obs, _, terminated, truncated, _ = vec.step(action)
        new = (terminated | truncated) & ~finished
        success |= terminated & new
        length[new] = t + 1
        finished |= new
        if finished.all():
            break
    return {"success_rate": float(success.mean()), "mean_length": float(length.mean())}


def train_maze_policy(config: MazePolicyConfig, log: LogFn | None = None) -> dict:
    """Train the policy and evaluate it on the held-out pairs.

    Returns a plain dict (loadable with torch.load(weights_only=True)): state_dict, the
    config as nested dicts, dims, the training curve and the held-out success rate.
    """
    vec = MazeNavVecEnv(config.num_envs, config.env)
    agent, summary = train_ppo(MazeRows(vec), config.ppo, log)
    starts, goals = held_out_pairs(config)
    evaluation = evaluate_policy(agent, config.env, starts, goals, seed=config.eval_seed)
    return {
        "state_dict": agent.state_dict(),
        "config": asdict(config),
        "dims": {"obs": agent.obs_dim, "critic": agent.critic_dim, "act": agent.act_dim},
        "curve": {"step": summary["step"], "rolling_success": summary["rolling_success"]},
        "wall_seconds": summary["wall_seconds"],
        "held_out_success": evaluation["success_rate"],
        "held_out_mean_length": evaluation["mean_length"],
    }


def config_from_dict(raw: dict) -> MazePolicyConfig:
    """Inverse of asdict for MazePolicyConfig (nested dataclasses, tuples restored)."""
    env = dict(raw["env"])
    env["sim"] = SimConfig(**env["sim"])
    return MazePolicyConfig(
        env=MazeNavConfig(**env),
        ppo=PPOConfig(**raw["ppo"]),
        **{k: v for k, v in raw.items() if k not in ("env", "ppo")},
    )


def policy_from_state(stored: dict) -> tuple[ActorCritic, MazePolicyConfig]:
    """Rebuild the trained policy and its config from `train_maze_policy`'s dict."""
    config = config_from_dict(stored["config"])
    dims = stored["dims"]
    agent = ActorCritic(dims["obs"], dims["critic"], dims["act"], hidden=config.ppo.hidden)
    agent.load_state_dict(stored["state_dict"])
    agent.eval()
    return agent, config
