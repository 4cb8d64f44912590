"""MAPPO in the open-space formation env: a shared actor, one centralised critic V(s).

The PPO core (mrdiff/rl/ppo.py) trains on rows; `FormationRows` makes one row per
(copy, agent). The actor sees the agent's local observation plus a one-hot agent id (the
actor is shared, the id lets it tell the formation places apart); the critic sees the
joint state of the copy, the same for every agent of that copy, so V is one scalar per
joint state. Every row gets the team reward.

With `critic = "set"` (any team size) the critic is the set critic of mrdiff/critics/team.py and
`TeamRows` trains it on teams of every size in `team_sizes` at once: one env per size,
each size with the same number of copies. The actor then observes its k nearest
neighbours instead of every robot and no agent id, so one actor fits every team size; the
critic row is the copy's team state, padded to the largest size.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from typing import Annotated, Literal, get_args

import numpy as np
import torch

from mrdiff.bounds import Count, Ge, NonNegativeInt, OpenShare
from mrdiff.critics.team import SetValueNet
from mrdiff.envs.formation import FormationConfig, FormationVecEnv
from mrdiff.joint_state import TEAM_FEATURES, joint_state_dim, pad_team
from mrdiff.numerics import torch_threads
from mrdiff.rl.ppo import ActorCritic, LogFn, PPOConfig, RowStep, train_ppo
from mrdiff.sim.car import SimConfig

__all__ = [
    "MappoConfig",
    "FormationRows",
    "TeamRows",
    "CriticKind",
    "training_phases",
    "train_mappo",
    "evaluate_formation",
    "mappo_config_from_dict",
    "policy_from_state",
]

WINDOW = 50
"""Episodes in the rolling means of the logged formation distances (as rolling_success)."""
CriticKind = Literal["joint", "set"]
TeamSize = Annotated[int, Ge(2)]
"""A team of at least two robots."""


def _paper_env() -> FormationConfig:
    # 35 m covers the maze scenario's 31 m from (-11, -11) to (11, 11) with margin; 2 m is
    # a short hop where the group mostly re-forms in place. Pairs closer than 0.75 m (rho_agent
    # plus a robot radius) are penalised: the cars' contact capsules keep centres >= 0.41 m
    # apart, so the 0.508 m shell is rarely visited and the critic barely learns it, while
    # crowded starts (spread 0, min separation 0.558 m) put pairs inside 0.75 m often.
    return FormationConfig(target_distance=(2.0, 35.0), proximity_radius=0.75)


def _paper_ppo() -> PPOConfig:
    # 2M rows = 500k team steps. Actor and critic are clipped apart: the critic's early
    # gradient is far larger than the actor's (docs/decisions.md, "MAPPO's team").
    return PPOConfig(
        total_steps=2_000_000, num_steps=64, learning_rate=1e-3, hidden=128, clip_separately=True
    )


@dataclass(frozen=True)
class MappoConfig:
    """The mappo_critic stage: the formation task, PPO over rows and evaluation."""

    env: FormationConfig = field(default_factory=_paper_env)
    """The formation task; start spread and target distance are sampled per episode."""
    ppo: PPOConfig = field(default_factory=_paper_ppo)
    """PPO hyperparameters; total_steps counts rows (copies x agents x steps)."""
    num_envs: Count = 64
    """Env copies stepped together during training (rows = num_envs x n_agents)."""
    eval_episodes: Count = 128
    """Evaluation episodes (deterministic actions) for the final formation error."""
    eval_seed: NonNegativeInt = 20_250
    """Seed of the evaluation episodes' starts and targets."""
    critic: CriticKind = "set"
    """"set": the set critic of any team size, trained on every size in team_sizes.
    "joint": V over the joint state of env.n_agents robots, the paper's layout."""
    team_sizes: tuple[TeamSize, ...] = (2, 3, 4, 6, 8, 12, 16)
    """"set" only: the team sizes trained together, num_envs // len(team_sizes) copies each
    (at least 1); 4 robots keep the paper's cross, other sizes a 1.5 m grid."""
    neighbours: Count = 3
    """"set" only: nearest other robots in each actor's observation."""
    set_hidden: Count = 128
    """"set" only: width of the critic's per-robot network (the actor keeps ppo.hidden); it
    runs once per robot and state, so it sets the guide's cost
    (`benchmarks.performance.planning_scale`)."""
    eval_team_sizes: tuple[TeamSize, ...] = (8, 16)
    """"set" only: team sizes evaluated besides the 4-robot cross (the scenarios' teams)."""
    warmup_share: OpenShare = 0.75
    """"set" only (the joint critic trains its one size throughout): share of ppo.total_steps
    trained first on warmup_team_sizes alone, the rest on team_sizes. Trained on every size
    from the start, the team holds its formation where it stands and never reaches its
    target (docs/decisions.md)."""
    warmup_team_sizes: tuple[TeamSize, ...] = (4,)
    """"set" only: the team sizes of the warm-up, num_envs // len(warmup_team_sizes) copies
    each."""

    def __post_init__(self) -> None:
        if self.num_envs < 1 or self.eval_episodes < 1:
            raise ValueError(
                f"num_envs and eval_episodes must be >= 1, got {self.num_envs}, "
                f"{self.eval_episodes}"
            )
        if self.critic not in get_args(CriticKind):
            raise ValueError(f"critic must be one of {get_args(CriticKind)}, got {self.critic!r}")
        if not self.team_sizes or min(self.team_sizes) < 2:
            raise ValueError(
                f"team_sizes must be a non-empty list of sizes >= 2, got {list(self.team_sizes)}"
            )
        if self.neighbours < 1 or self.set_hidden < 1:
            raise ValueError(
                f"neighbours and set_hidden must be >= 1, got {self.neighbours}, {self.set_hidden}"
            )
        if any(n < 2 for n in self.eval_team_sizes):
            raise ValueError(f"eval_team_sizes must be >= 2, got {list(self.eval_team_sizes)}")
        if not 0 <= self.warmup_share < 1:
            raise ValueError(f"warmup_share must be in [0, 1), got {self.warmup_share}")
        if not self.warmup_team_sizes or min(self.warmup_team_sizes) < 2:
            raise ValueError(
                "warmup_team_sizes must be a non-empty list of sizes >= 2, got "
                f"{list(self.warmup_team_sizes)}"
            )

    def team_env(self, n_agents: int) -> FormationConfig:
        """The formation task for a team of n_agents in the set critic's set-up."""
        return replace(self.env, n_agents=n_agents, offsets=None, neighbours=self.neighbours)


def finished_episode(info: dict, copy: int) -> dict:
    """The record of copy's finished episode from FormationVecEnv.step's info."""
    return {
        "return": float(info["episode_return"][copy]),
        "length": int(info["episode_length"][copy]),
        "success": bool(info["success"][copy]),
        "formation_error": float(info["final_formation_error"][copy]),
    }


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
                episode = finished_episode(info, i)
                episode["goal_distance"] = info["final_goal_distance"][i].tolist()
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


class TeamRows:
    """Several FormationVecEnvs, one per team size, as PPO rows for the set critic.

    Rows are each env's (copy, agent) rows in turn; the actor sees the agent's observation
    (the same width for every size: `FormationConfig.neighbours`), the critic the copy's
    team state padded to `pad_to` robots and flattened. Finished episodes in `recent` also
    carry their team size "n".
    """

    def __init__(self, vecs: list[FormationVecEnv], pad_to: int | None = None):
        widths = {vec.config.obs_dim for vec in vecs}
        if len(widths) != 1 or any(vec.config.neighbours is None for vec in vecs):
            raise ValueError("every env must observe the same number of nearest neighbours")
        self.vecs = vecs
        self.sizes = [vec.n_agents for vec in vecs]
        self.pad_to = pad_to or max(self.sizes)
        self.num_rows = sum(vec.num_envs * vec.n_agents for vec in vecs)
        self.obs_dim = widths.pop()
        self.critic_dim = self.pad_to * TEAM_FEATURES
        self.act_dim = 2
        self._bounds = np.cumsum([0] + [vec.num_envs * vec.n_agents for vec in vecs])
        # A copy's rows share its team state: the critic runs on its first row only.
        copy_sizes = np.concatenate([np.full(vec.num_envs, vec.n_agents) for vec in vecs])
        self.critic_index = np.repeat(np.arange(len(copy_sizes)), copy_sizes)
        self.critic_rows = np.cumsum(np.r_[0, copy_sizes[:-1]])
        self.row_groups = np.repeat(copy_sizes, copy_sizes)  # each row's team size
        self.recent: deque[dict] = deque(maxlen=WINDOW)

    def _critic_rows(self, vec: FormationVecEnv, team: np.ndarray) -> np.ndarray:
        padded = pad_team(torch.from_numpy(team), self.pad_to).flatten(start_dim=-2).numpy()
        return np.repeat(padded, vec.n_agents, axis=0)

    def reset(self, seed: int) -> tuple[np.ndarray, np.ndarray]:
        obs = [vec.reset(seed=seed + k)[0] for k, vec in enumerate(self.vecs)]
        critic = [self._critic_rows(vec, vec.team_state()) for vec in self.vecs]
        return _stack_actor(obs), np.concatenate(critic)

    def step(self, actions: np.ndarray) -> RowStep:
        obs, critic, finals, parts, episodes = [], [], [], [], []
        for k, vec in enumerate(self.vecs):
            rows = actions[self._bounds[k] : self._bounds[k + 1]]
            o, _, reward, terminated, truncated, info = vec.step(rows.reshape(vec.num_envs, -1, 2))
            current = self._critic_rows(vec, vec.team_state())
            final = current
            if info:
                final = self._critic_rows(vec, info["final_team_state"])
                for i in np.flatnonzero(info["_episode"]):
                    episode = {**finished_episode(info, i), "n": vec.n_agents}
                    episodes.append(episode)
                    self.recent.append(episode)
            obs.append(o)
            critic.append(current)
            finals.append(final)
            n = vec.n_agents
            parts.append([np.repeat(x, n) for x in (reward, terminated, truncated)])
        reward, terminated, truncated = (np.concatenate(x) for x in zip(*parts, strict=True))
        return RowStep(
            _stack_actor(obs),
            np.concatenate(critic),
            reward,
            terminated,
            truncated,
            np.concatenate(finals),
            episodes,
        )


def _stack_actor(obs: list[np.ndarray]) -> np.ndarray:
    """Each env's observations [M, N, d] as rows [M N, d], the envs in turn."""
    return np.concatenate([o.reshape(-1, o.shape[-1]) for o in obs])


def _eval_rows(config: MappoConfig, count: int, n_agents: int | None):
    """The env and row adapter of evaluation, laid out as in training."""
    if config.critic == "set":
        n = n_agents or 4
        vec = FormationVecEnv(count, config.team_env(n))
        # The actor plays any size; the critic rows (unused here) fit the larger team.
        return vec, TeamRows([vec], pad_to=max(*config.team_sizes, n))
    if n_agents not in (None, config.env.n_agents):
        raise ValueError(
            f"the joint critic's team has {config.env.n_agents} robots; cannot evaluate "
            f"{n_agents} (train with critic 'set' for other team sizes)"
        )
    vec = FormationVecEnv(count, config.env)
    return vec, FormationRows(vec)


def evaluate_formation(
    agent: ActorCritic,
    config: MappoConfig,
    *,
    episodes: int | None = None,
    record: int = 1,
    n_agents: int | None = None,
) -> dict:
    """One deterministic episode per copy from seeded starts; their final state statistics.

    n_agents: the team size (the set critic's actor plays any; default 4). Returns success
    rate, final formation error (mean, median, max over episodes), mean final distance of
    each robot to its formation target, episode lengths and, for the first `record`
    episodes, each robot's distance to its formation target at every step ([record][T][N]).
    """
    count = episodes or config.eval_episodes
    vec, rows = _eval_rows(config, count, n_agents)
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
        step = rows.step(action)
        obs, info = step.obs, vec.last_info
        for k, distances in enumerate(trace):
            if not done[k]:
                distances.append(vec.last_goal_distance[k].tolist())
        terminated, truncated = step.terminated[:: vec.n_agents], step.truncated[:: vec.n_agents]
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


def _rows_and_agent(config: MappoConfig) -> tuple[FormationRows | TeamRows, ActorCritic | None]:
    """The training rows, and the set critic's actor-critic (None: train_ppo's default MLP)."""
    if config.critic == "joint":
        return FormationRows(FormationVecEnv(config.num_envs, config.env)), None
    rows = _team_rows(config, config.team_sizes)
    torch.manual_seed(config.ppo.seed)
    agent = ActorCritic(
        rows.obs_dim,
        rows.critic_dim,
        rows.act_dim,
        hidden=config.ppo.hidden,
        init_log_std=config.ppo.init_log_std,
        critic=SetValueNet(config.set_hidden),
    )
    return rows, agent


def _team_rows(config: MappoConfig, sizes: tuple[int, ...]) -> TeamRows:
    """The set critic's training rows over teams of `sizes`, padded to the largest."""
    copies = max(1, config.num_envs // len(sizes))
    rows = TeamRows([FormationVecEnv(copies, config.team_env(n)) for n in sizes])
    rows.recent = deque(maxlen=WINDOW * len(sizes))
    return rows


def training_phases(config: MappoConfig, rows) -> list[tuple[object, PPOConfig]]:
    """(rows, PPO config) of each training phase: the warm-up, if any, then every size."""
    if not config.warmup_share or config.critic != "set":
        return [(rows, config.ppo)]
    warm = round(config.ppo.total_steps * config.warmup_share)
    return [
        (_team_rows(config, config.warmup_team_sizes), replace(config.ppo, total_steps=warm)),
        # Its own seed: the second phase does not replay the warm-up's episodes.
        (
            rows,
            replace(
                config.ppo, total_steps=config.ppo.total_steps - warm, seed=config.ppo.seed + 1
            ),
        ),
    ]


def train_mappo(config: MappoConfig, log: LogFn | None = None) -> dict:
    """Train MAPPO on the formation env, evaluate it, return a weights_only-loadable dict.

    log(step, metrics) gets train_ppo's metrics (losses, rolling_success, episode_return)
    plus, over the last WINDOW episodes, each robot's distance to its formation target at
    the episode's end ("formation_distance_robot_<i>") and the final formation error. The
    set critic logs, instead of each robot, each team size's final formation error over the
    last WINDOW episodes per size ("formation_error_n<size>").
    """
    # Built at the stage's thread count: torch's orthogonal init (a QR) gives other bits at
    # another count, so the process's count would choose the initial weights.
    with torch_threads(config.ppo.torch_threads):
        rows, agent = _rows_and_agent(config)
    curves: dict[str, list] = {
        "step": [],
        "rolling_success": [],
        "episode_return": [],
        "formation_error": [],
        "formation_distance": [],
        "value_loss": [],
    }
    if config.critic == "set":
        curves["labels"] = [f"{n} robots" for n in config.team_sizes]

    def log_update(rows, offset: int, step: int, metrics: dict) -> None:
        step += offset
        metrics = dict(metrics)
        recent = list(rows.recent)
        error = float(np.mean([e["formation_error"] for e in recent])) if recent else np.nan
        if config.critic == "set":
            lines = [
                np.mean([e["formation_error"] for e in recent if e["n"] == n] or [np.nan])
                for n in config.team_sizes
            ]
            names = [f"formation_error_n{n}" for n in config.team_sizes]
        else:
            if recent:
                lines = np.mean([e["goal_distance"] for e in recent], axis=0)
            else:  # no episode has ended yet: nothing to average
                lines = np.full(rows.n_agents, np.nan)
            names = [f"formation_distance_robot_{i}" for i in range(rows.n_agents)]
        metrics |= {name: float(value) for name, value in zip(names, lines, strict=True)}
        metrics["formation_error"] = error
        curves["step"].append(step)
        curves["formation_distance"].append([float(v) for v in lines])
        for name in ("rolling_success", "episode_return", "formation_error", "value_loss"):
            curves[name].append(float(metrics[name]))
        if log is not None:
            log(step, metrics)

    wall_seconds, global_step = 0.0, 0
    for phase_rows, ppo in training_phases(config, rows):
        phase_log = functools.partial(log_update, phase_rows, global_step)
        agent, summary = train_ppo(phase_rows, ppo, phase_log, agent=agent)
        wall_seconds += summary["wall_seconds"]
        global_step += summary["global_step"]
    agent.eval()
    evaluation = evaluate_formation(agent, config)
    by_size = {}
    if config.critic == "set":
        for n in sorted({4, *config.eval_team_sizes}):
            result = evaluate_formation(agent, config, n_agents=n, record=0)
            by_size[str(n)] = {k: v for k, v in result.items() if k != "trace"}
    state = agent.state_dict()
    return {
        "critic_state_dict": agent.critic.state_dict(),
        "actor_state_dict": {k: v for k, v in state.items() if not k.startswith("critic.")},
        "config": asdict(config),
        "dims": {
            "obs": agent.obs_dim,
            "critic": agent.critic_dim,
            "act": agent.act_dim,
            "n_agents": rows.n_agents if config.critic == "joint" else None,
        },
        # The 4-robot cross for the set critic too: the value-field figure's team.
        "offsets": config.env.offset_array().tolist(),
        "control_period": config.env.sim.control_period,
        "curves": curves,
        "evaluation": evaluation,
        "evaluation_by_size": by_size,
        "wall_seconds": wall_seconds,
        "global_step": global_step,
    }


def mappo_config_from_dict(raw: dict) -> MappoConfig:
    """Inverse of asdict for MappoConfig (nested dataclasses and tuples restored)."""
    env = dict(raw["env"])
    env["sim"] = SimConfig(**env["sim"])
    for name in ("target_distance", "spawn_spread"):
        env[name] = tuple(env[name])
    if env["offsets"] is not None:
        env["offsets"] = tuple(tuple(o) for o in env["offsets"])
    rest = {k: v for k, v in raw.items() if k not in ("env", "ppo")}
    for name in ("team_sizes", "eval_team_sizes", "warmup_team_sizes"):
        if name in rest:
            rest[name] = tuple(rest[name])
    return MappoConfig(env=FormationConfig(**env), ppo=PPOConfig(**raw["ppo"]), **rest)


def policy_from_state(stored: dict) -> tuple[ActorCritic, MappoConfig]:
    """Rebuild the trained actor-critic and its config from `train_mappo`'s dict."""
    config = mappo_config_from_dict(stored["config"])
    dims, hidden = stored["dims"], config.ppo.hidden
    critic_net = SetValueNet(config.set_hidden) if config.critic == "set" else None
    agent = ActorCritic(dims["obs"], dims["critic"], dims["act"], hidden=hidden, critic=critic_net)
    critic = {f"critic.{k}": v for k, v in stored["critic_state_dict"].items()}
    agent.load_state_dict({**stored["actor_state_dict"], **critic})
    agent.eval()
    return agent, config
