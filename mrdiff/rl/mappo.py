"""MAPPO in the open-space formation env: a shared actor, one centralised critic V(s).

The PPO core (mrdiff/rl/ppo.py) trains on rows; `FormationRows` makes one row per
(copy, agent). The actor sees the agent's local observation plus a one-hot agent id (the
actor is shared, the id lets it tell the formation places apart); the critic sees the
joint state of the copy, the same for every agent of that copy, so V is one scalar per
joint state. Every row gets the team reward.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from mrdiff.envs.formation import FormationConfig, FormationVecEnv
from mrdiff.joint_state import joint_state_dim
from mrdiff.rl.ppo import ActorCritic, LogFn, PPOConfig, RowStep, train_ppo
from mrdiff.sim.car import SimConfig

__all__ = [
    "MappoConfig",
    "FormationRows",
    "train_mappo",
    "evaluate_formation",
    "mappo_config_from_dict",
    "policy_from_state",
]

WINDOW = 50
"""Episodes in the rolling means of the logged formation distances (as rolling_success)."""


def _paper_env() -> FormationConfig:
    # 35 m covers the maze scenario's 31 m from (-11, -11) to (11, 11) with margin; 2 m is
    # a short hop where the group mostly re-forms in place. Pairs closer than 0.75 m (rho_agent
    # plus a robot radius) are penalised: the cars' contact capsules keep centres >= 0.41 m
    # apart, so the 0.508 m shell is rarely visited and the critic barely learns it, while
    # crowded starts (spread 0, min separation 0.558 m) put pairs inside 0.75 m often.
    return FormationConfig(target_distance=(2.0, 35.0), proximity_radius=0.75)


def _paper_ppo() -> PPOConfig:
    # 2M rows = 500k team steps: ~4 min on this 2-core machine beside another job.
    return PPOConfig(total_steps=2_000_000, num_steps=64, learning_rate=1e-3, hidden=128)


@dataclass(frozen=True)
class MappoConfig:
    """The mappo_critic stage: the formation task, PPO over rows and evaluation."""

    env: FormationConfig = field(default_factory=_paper_env)
    """The formation task; start spread and target distance are sampled per episode."""
    ppo: PPOConfig = field(default_factory=_paper_ppo)
    """PPO hyperparameters; total_steps counts rows (copies x agents x steps)."""
    num_envs: int = 64
    """Env copies stepped together during training (rows = num_envs x n_agents)."""
    eval_episodes: int = 128
    """Evaluation episodes (deterministic actions) for the final formation error."""
    eval_seed: int = 20_250
    """Seed of the evaluation episodes' starts and targets."""

    def __post_init__(self) -> None:
        if self.num_envs < 1 or self.eval_episodes < 1:
            raise ValueError(
                f"num_envs and eval_episodes must be >= 1, got {self.num_envs}, "
                f"{self.eval_episodes}"
            )


class FormationRows:
    """FormationVecEnv as PPO rows: row copy * N + agent; critic input = joint state.

    Finished episodes are kept in `recent` (the last WINDOW) with each robot's distance to
    its formation target (target + offset_i) at the episode's end.
    """

    def __init__(self, vec: FormationVecEnv):
        self.vec = vec
        self.n_agents = n = vec.n_agents
        self.num_rows = vec.num_envs * n
        self.obs_dim = vec.config.obs_dim + n
        self.critic_dim = joint_state_dim(n)
        self.act_dim = 2
        self._agent_id = np.tile(np.eye(n, dtype=np.float32), (vec.num_envs, 1))
        self.recent: deque[dict] = deque(maxlen=WINDOW)

    def rows(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """obs [M, N, d] and state [M, D] to actor rows [M N, d + N] and critic rows [M N, D]."""
        actor = np.concatenate([obs.reshape(self.num_rows, -1), self._agent_id], axis=-1)
        return actor, np.repeat(state, self.n_agents, axis=0)

    def reset(self, seed: int) -> tuple[np.ndarray, np.ndarray]:
        return self.rows(*self.vec.reset(seed=seed))

    def step(self, actions: np.ndarray) -> RowStep:
        n = self.n_agents
        obs, state, reward, terminated, truncated, info = self.vec.step(
            actions.reshape(self.vec.num_envs, n, 2)
        )
        actor, critic = self.rows(obs, state)
        final, episodes = critic, []
        if info:
            final = np.repeat(info["final_state"], n, axis=0)
            for i in np.flatnonzero(info["_episode"]):
                episode = {
                    "return": float(info["episode_return"][i]),
                    "length": int(info["episode_length"][i]),
                    "success": bool(info["success"][i]),
                    "formation_error": float(info["final_formation_error"][i]),
                    "goal_distance": info["final_goal_distance"][i].tolist(),
                }
                episodes.append(episode)
                self.recent.append(episode)
        return RowStep(
            actor,
            critic,
            np.repeat(reward, n),
            np.repeat(terminated, n),
            np.repeat(truncated, n),
            final,
            episodes,
        )


def evaluate_formation(
    agent: ActorCritic, config: MappoConfig, *, episodes: int | None = None, record: int = 1
) -> dict:
    """One deterministic episode per copy from seeded starts; their final state statistics.

    Returns success rate, final formation error (mean, median, max over episodes), mean final
    distance of each robot to its formation target, episode lengths and, for the first
    `record` episodes, each robot's distance to its formation target at every step
    ([record][T][N]).
    """
    count = episodes or config.eval_episodes
    vec = FormationVecEnv(count, config.env)
    rows = FormationRows(vec)
    obs, _ = rows.reset(config.eval_seed)
    done = np.zeros(count, dtype=bool)
    success = np.zeros(count, dtype=bool)
    error = np.zeros(count)
    goal_distance = np.zeros((count, vec.n_agents))
    length = np.zeros(count, dtype=np.int64)
    trace = [[] for _ in range(min(record, count))]
    for _ in range(config.env.max_steps):
        with torch.no_grad():
            action = agent.act(torch.as_tensor(obs), deterministic=True).numpy()
        obs, state, _, terminated, truncated, info = vec.step(action.reshape(count, -1, 2))
        obs = rows.rows(obs, state)[0]
        for k, distances in enumerate(trace):
            if not done[k]:
                distances.append(vec.last_goal_distance[k].tolist())
        new = (terminated | truncated) & ~done
        if new.any():
            success[new] = terminated[new]
            error[new] = info["final_formation_error"][new]
            goal_distance[new] = info["final_goal_distance"][new]
            length[new] = info["episode_length"][new]
            done |= new
        if done.all():
            break
    return {
        "success_rate": float(success.mean()),
        "formation_error": float(error.mean()),
        "formation_error_median": float(np.median(error)),
        "formation_error_max": float(error.max()),
        "goal_distance": goal_distance.mean(axis=0).tolist(),
        "mean_length": float(length.mean()),
        "trace": trace,
    }


def train_mappo(config: MappoConfig, log: LogFn | None = None) -> dict:
    """Train MAPPO on the formation env, evaluate it, return a weights_only-loadable dict.

    log(step, metrics) gets train_ppo's metrics (losses, rolling_success, episode_return)
    plus, over the last WINDOW episodes, each robot's distance to its formation target at
    the episode's end ("formation_distance_robot_<i>") and the final formation error.
    """
    vec = FormationVecEnv(config.num_envs, config.env)
    rows = FormationRows(vec)
    curves: dict[str, list] = {
        "step": [],
        "rolling_success": [],
        "episode_return": [],
        "formation_error": [],
        "formation_distance": [],
        "value_loss": [],
    }

    def log_update(step: int, metrics: dict) -> None:
        metrics = dict(metrics)
        if rows.recent:
            distances = np.mean([e["goal_distance"] for e in rows.recent], axis=0)
            error = float(np.mean([e["formation_error"] for e in rows.recent]))
        else:  # no episode has ended yet: nothing to average
            distances, error = np.full(rows.n_agents, np.nan), float("nan")
        for i, d in enumerate(distances):
            metrics[f"formation_distance_robot_{i}"] = float(d)
        metrics["formation_error"] = error
        curves["step"].append(step)
        curves["formation_distance"].append(distances.tolist())
        for name in ("rolling_success", "episode_return", "formation_error", "value_loss"):
            curves[name].append(float(metrics[name]))
        if log is not None:
            log(step, metrics)

    agent, summary = train_ppo(rows, config.ppo, log_update)
    agent.eval()
    evaluation = evaluate_formation(agent, config)
    state = agent.state_dict()
    return {
        "critic_state_dict": agent.critic.state_dict(),
        "actor_state_dict": {k: v for k, v in state.items() if not k.startswith("critic.")},
        "config": asdict(config),
        "dims": {
            "obs": agent.obs_dim,
            "critic": agent.critic_dim,
            "act": agent.act_dim,
            "n_agents": rows.n_agents,
        },
        "offsets": vec.offsets.tolist(),
        "control_period": config.env.sim.control_period,
        "curves": curves,
        "evaluation": evaluation,
        "wall_seconds": summary["wall_seconds"],
        "global_step": summary["global_step"],
    }


def mappo_config_from_dict(raw: dict) -> MappoConfig:
    """Inverse of asdict for MappoConfig (nested dataclasses and tuples restored)."""
    env = dict(raw["env"])
    env["sim"] = SimConfig(**env["sim"])
    for name in ("target_distance", "spawn_spread"):
        env[name] = tuple(env[name])
    if env["offsets"] is not None:
        env["offsets"] = tuple(tuple(o) for o in env["offsets"])
    return MappoConfig(
        env=FormationConfig(**env),
        ppo=PPOConfig(**raw["ppo"]),
        **{k: v for k, v in raw.items() if k not in ("env", "ppo")},
    )


def policy_from_state(stored: dict) -> tuple[ActorCritic, MappoConfig]:
    """Rebuild the trained actor-critic and its config from `train_mappo`'s dict."""
    config = mappo_config_from_dict(stored["config"])
    dims = stored["dims"]
    agent = ActorCritic(dims["obs"], dims["critic"], dims["act"], hidden=config.ppo.hidden)
    critic = {f"critic.{k}": v for k, v in stored["critic_state_dict"].items()}
    agent.load_state_dict({**stored["actor_state_dict"], **critic})
    agent.eval()
    return agent, config
