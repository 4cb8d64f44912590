"""One PPO core for PPO and MAPPO (clipped surrogate, GAE), CleanRL-style.

The core trains on *rows*: a row is one acting agent in one env copy. A single-agent env
has one row per copy and its critic sees the observation; a multi-agent env has one row
per (copy, agent), the actor sees the agent's local observation and the critic the joint
state. Envs are adapted to `RowEnv`; nothing here knows which one it trains.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Annotated, Protocol

import numpy as np
import torch
from torch import nn

from mrdiff.bounds import Count, Discount, Ge, Le, NonNegative, NonNegativeInt, Positive
from mrdiff.critics.networks import mlp
from mrdiff.numerics import torch_threads

__all__ = [
    "PPOConfig",
    "mlp",
    "ActorCritic",
    "RowEnv",
    "RowStep",
    "gae",
    "normalised_advantages",
    "train_ppo",
    "LogFn",
]

LogFn = Callable[[int, dict], None]


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters; defaults suit the maze car on 2 CPU cores."""

    total_steps: Count = 1_000_000
    """Env rows stepped in all (copies x agents x steps)."""
    num_steps: Count = 64
    """Steps per row between updates."""
    learning_rate: Positive = 1e-3
    """Adam learning rate (annealed linearly to 0 when anneal_lr)."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over training."""
    gamma: Discount = 0.99
    """Discount of future rewards."""
    gae_lambda: Discount = 0.95
    """GAE's lambda: how far advantages look ahead."""
    update_epochs: Count = 4
    """PPO epochs over each batch."""
    num_minibatches: Count = 4
    """Minibatches each batch is split into per epoch."""
    clip_coef: Positive = 0.2
    """PPO's epsilon: the ratio is clipped to [1 - eps, 1 + eps]."""
    ent_coef: NonNegative = 0.0
    """Weight of the entropy bonus in the loss."""
    vf_coef: NonNegative = 0.5
    """Weight of the value loss beside the policy loss."""
    max_grad_norm: Positive = 0.5
    """Gradients are clipped to this global norm."""
    clip_separately: bool = False
    """Clip the actor's and the critic's gradients to max_grad_norm each, not together: a
    critic whose returns are large (a 16-robot team's summed pair penalties) otherwise sets
    the shared clip and shrinks the actor's step below Adam's eps."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    norm_adv_per_group: bool = False
    """With norm_adv, normalise each group of rows on its own (an env's `row_groups`: the
    team size of each row), so that no group's spread of returns sets the others' scale."""
    hidden: Count = 128
    """Width of the two hidden layers of actor and critic."""
    init_log_std: Annotated[float, Ge(-10), Le(2)] = -0.5
    """Initial log standard deviation of the Gaussian policy."""
    seed: NonNegativeInt = 0
    """Seed of the networks and the training episodes."""
    torch_threads: Count = 1
    """Threads for torch; the simulator's thread pool uses the cores meanwhile."""

    def __post_init__(self) -> None:
        for name in ("total_steps", "num_steps", "update_epochs", "num_minibatches", "hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("gamma", "gae_lambda"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        if self.learning_rate <= 0 or self.clip_coef <= 0:
            raise ValueError("learning_rate and clip_coef must be positive")


class ActorCritic(nn.Module):
    """Gaussian actor on observations [B, obs_dim]; critic on its own input [B, critic_dim].

    critic: any module mapping [B, critic_dim] to [B, 1] (the set critic's SetValueNet);
    default an MLP of the same width as the actor.
    """

    def __init__(
        self,
        obs_dim: int,
        critic_dim: int,
        act_dim: int,
        *,
        hidden: int = 128,
        init_log_std: float = -0.5,
        critic: nn.Module | None = None,
    ):
        super().__init__()
        self.obs_dim, self.critic_dim, self.act_dim = obs_dim, critic_dim, act_dim
        self.actor_mean = mlp(obs_dim, act_dim, hidden, out_gain=0.01)
        self.actor_log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))
        self.critic = critic if critic is not None else mlp(critic_dim, 1, hidden, out_gain=1.0)

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(critic_obs).squeeze(-1)

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.actor_mean(obs)
        return torch.distributions.Normal(mean, self.actor_log_std.exp().expand_as(mean))

    def act(self, obs: torch.Tensor, *, deterministic: bool = False) -> torch.Tensor:
        dist = self.distribution(obs)
        return dist.mean if deterministic else dist.sample()


@dataclass
class RowStep:
    """What a RowEnv returns for one step; arrays over rows [B, ...]."""

    obs: np.ndarray
    critic_obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_critic_obs: np.ndarray
    """Critic input of the state each row's episode ended in (rows that did not end: any)."""
    episodes: list[dict]
    """One dict per finished episode: at least return, length, success."""


class RowEnv(Protocol):
    """A batch of rows. An env may also set `critic_rows`: indices of the rows whose critic
    inputs are the distinct ones, with `critic_index` mapping every row to its position in
    critic_rows (rows of one team share one team state). The critic then runs, and its
    loss averages, over the distinct inputs only."""

    num_rows: int
    obs_dim: int
    critic_dim: int
    act_dim: int

    def reset(self, seed: int) -> tuple[np.ndarray, np.ndarray]: ...

    def step(self, actions: np.ndarray) -> RowStep: ...


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    done: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimates and returns, arrays [T, B].

    next_values[t] is the value of the state after step t: of the final state where the
    episode was truncated (the bootstrap), ignored where it terminated. done = terminated
    or truncated cuts the recursion at episode ends:
        delta_t = r_t + gamma (1 - terminated_t) V(s_t+1) - V(s_t)
        A_t = delta_t + gamma lam (1 - done_t) A_t+1
    """
    advantages = np.zeros_like(rewards, dtype=np.float64)
    last = np.zeros(rewards.shape[1:], dtype=np.float64)
    for t in reversed(range(len(rewards))):
        delta = rewards[t] + gamma * (1.0 - terminated[t]) * next_values[t] - values[t]
        last = delta + gamma * lam * (1.0 - done[t]) * last
        advantages[t] = last
    return advantages, advantages + values


def normalised_advantages(
    advantages: torch.Tensor, groups: torch.Tensor | None = None
) -> torch.Tensor:
    """Advantages less their mean over their std, within each group (None: as a whole)."""
    if groups is None:
        return (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    out = torch.empty_like(advantages)
    for group in torch.unique(groups):
        mask = groups == group
        part = advantages[mask]
        std = part.std() if len(part) > 1 else part.new_zeros(())
        out[mask] = (part - part.mean()) / (std + 1e-8)
    return out


def train_ppo(
    env: RowEnv,
    config: PPOConfig,
    log: LogFn | None = None,
    agent: ActorCritic | None = None,
) -> tuple[ActorCritic, dict]:
    """Train an ActorCritic on env; returns it and a summary dict.

    log(step, metrics) receives, after every update, the losses, the rolling success rate
    over the last 50 episodes ("rolling_success") and the mean episode return.
    """
    torch.manual_seed(config.seed)
    with torch_threads(config.torch_threads):
        return _train(env, config, log or (lambda step, metrics: None), agent)


def _train(env: RowEnv, cfg: PPOConfig, log: LogFn, agent: ActorCritic | None):
    agent = agent or ActorCritic(
        env.obs_dim, env.critic_dim, env.act_dim, hidden=cfg.hidden, init_log_std=cfg.init_log_std
    )
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg.learning_rate, eps=1e-5)
    if cfg.clip_separately:
        critic_params = list(agent.critic.parameters())
        critic_ids = {id(p) for p in critic_params}
        actor_params = [p for p in agent.parameters() if id(p) not in critic_ids]
        clip_groups = [actor_params, critic_params]
    else:
        clip_groups = [list(agent.parameters())]
    T, B = cfg.num_steps, env.num_rows
    batch_size = T * B
    minibatch_size = max(1, batch_size // cfg.num_minibatches)
    num_updates = max(1, cfg.total_steps // batch_size)

    b_obs = torch.zeros((T, B, env.obs_dim))
    b_critic = torch.zeros((T, B, env.critic_dim))
    b_actions = torch.zeros((T, B, env.act_dim))
    b_logprobs = torch.zeros((T, B))
    rewards, values, next_values = (np.zeros((T, B)) for _ in range(3))
    terminated, done = np.zeros((T, B)), np.zeros((T, B))

    # Rows of one team share a critic input: V once per distinct input (identity: none shared).
    distinct = getattr(env, "critic_rows", None)
    shared = distinct is not None
    distinct = np.asarray(distinct) if shared else np.arange(B)
    spread = getattr(env, "critic_index", None)
    spread = np.arange(B) if spread is None else np.asarray(spread)

    groups = getattr(env, "row_groups", None) if cfg.norm_adv_per_group else None
    f_groups = None if groups is None else torch.as_tensor(np.tile(np.asarray(groups), T))

    def row_values(critic_input: torch.Tensor) -> np.ndarray:
        with torch.no_grad():
            return agent.value(critic_input[distinct]).numpy()[spread]

    obs, critic_obs = (torch.as_tensor(x, dtype=torch.float32) for x in env.reset(cfg.seed))
    recent = deque(maxlen=50)
    returns_window = deque(maxlen=50)
    global_step, start = 0, time.perf_counter()
    history = {"rolling_success": [], "step": []}

    for update in range(num_updates):
        if cfg.anneal_lr:
            optimizer.param_groups[0]["lr"] = cfg.learning_rate * (1.0 - update / num_updates)
        # 1. Roll out T steps of every row with the current policy.
        for t in range(T):
            with torch.no_grad():
                dist = agent.distribution(obs)
                action = dist.sample()
                b_logprobs[t] = dist.log_prob(action).sum(-1)
            values[t] = row_values(critic_obs)
            b_obs[t], b_critic[t], b_actions[t] = obs, critic_obs, action
            step = env.step(action.numpy())
            global_step += B
            rewards[t], terminated[t] = step.reward, step.terminated
            done[t] = step.terminated | step.truncated
            obs = torch.as_tensor(step.obs, dtype=torch.float32)
            critic_obs = torch.as_tensor(step.critic_obs, dtype=torch.float32)
            next_values[t] = row_values(critic_obs)
            if step.truncated.any():  # 2. bootstrap from the state the episode ended in
                final = torch.as_tensor(step.final_critic_obs, dtype=torch.float32)
                cut = np.flatnonzero(step.truncated)
                next_values[t, cut] = row_values(final)[cut]
            for episode in step.episodes:
                recent.append(float(episode["success"]))
                returns_window.append(float(episode["return"]))

        # 3. Advantages by GAE, then minibatch epochs of the clipped objective.
        advantages, returns = gae(
            rewards, values, next_values, terminated, done, cfg.gamma, cfg.gae_lambda
        )
        f_obs = b_obs.reshape(batch_size, -1)
        f_actions, f_logprobs = b_actions.reshape(batch_size, -1), b_logprobs.reshape(-1)
        f_adv = torch.as_tensor(advantages.reshape(-1), dtype=torch.float32)
        f_critic = b_critic[:, distinct].reshape(T * len(distinct), -1)
        f_returns = torch.as_tensor(returns[:, distinct].reshape(-1), dtype=torch.float32)
        value_batch = max(1, len(f_critic) // cfg.num_minibatches)
        clipfracs, approx_kl = [], torch.tensor(0.0)
        for _epoch in range(cfg.update_epochs):
            order = torch.randperm(batch_size)
            value_order = torch.randperm(len(f_critic)) if shared else order
            for k, begin in enumerate(range(0, batch_size, minibatch_size)):
                mb = order[begin : begin + minibatch_size]
                vb = value_order[k * value_batch : (k + 1) * value_batch] if shared else mb
                dist = agent.distribution(f_obs[mb])
                logratio = dist.log_prob(f_actions[mb]).sum(-1) - f_logprobs[mb]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs.append(((ratio - 1.0).abs() > cfg.clip_coef).float().mean().item())
                mb_adv = f_adv[mb]
                if cfg.norm_adv:
                    mb_adv = normalised_advantages(
                        mb_adv, None if f_groups is None else f_groups[mb]
                    )
                pg_loss = torch.max(
                    -mb_adv * ratio,
                    -mb_adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef),
                ).mean()
                v_loss = 0.5 * (agent.value(f_critic[vb]) - f_returns[vb]).square().mean()
                entropy = dist.entropy().sum(-1).mean()
                loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                for group in clip_groups:
                    nn.utils.clip_grad_norm_(group, cfg.max_grad_norm)
                optimizer.step()

        variance = np.var(returns)
        explained = np.nan if variance == 0 else 1 - np.var(returns - values) / variance
        metrics = {
            "rolling_success": float(np.mean(recent)) if recent else 0.0,
            "episode_return": float(np.mean(returns_window)) if returns_window else 0.0,
            "policy_loss": pg_loss.item(),
            "value_loss": v_loss.item(),
            "entropy": entropy.item(),
            "approx_kl": approx_kl.item(),
            "clipfrac": float(np.mean(clipfracs)),
            "explained_variance": float(explained),
            "learning_rate": optimizer.param_groups[0]["lr"],
            "steps_per_second": global_step / (time.perf_counter() - start),
        }
        history["rolling_success"].append(metrics["rolling_success"])
        history["step"].append(global_step)
        log(global_step, metrics)

    summary = {
        "global_step": global_step,
        "wall_seconds": time.perf_counter() - start,
        "config": asdict(cfg),
        **history,
    }
    return agent, summary
