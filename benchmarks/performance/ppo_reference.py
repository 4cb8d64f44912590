"""Our PPO against stable-baselines3's PPO on the maze-navigation task.

Both trainers step the identical batched simulator (MazeNavVecEnv, --num-envs copies, reset
with --seed), SB3 through a thin VecEnv adapter that reports finished copies' last
observations as "terminal_observation" and truncations as "TimeLimit.truncated", so that both
bootstrap truncated episodes from the state they ended in. Same env-step budget (--steps,
rounded down to whole rollouts of num_envs x 64 so that both run the same number of updates)
and matching hyperparameters: 64 steps per copy per rollout, 4 minibatches, 4 epochs, lr 1e-3
decayed linearly (SB3's schedule shifted by one update to match ours exactly), gamma 0.99,
GAE 0.95, clip 0.2, no entropy bonus, vf 0.5, max grad norm 0.5, separate [128, 128] tanh actor
and critic with orthogonal init, log std -0.5, one torch thread. One known difference: SB3's
value loss is the plain MSE, ours 0.5 x MSE, so at vf 0.5 SB3 weighs it twice as much (the
networks are separate, so this only shifts the shared gradient-norm clip).

Each deterministic policy is then evaluated with the same `evaluate_policy` on the same
`held_out_pairs`. Printed: held-out success rate, mean episode length, training wall time
and env-steps/s; the last line is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.ppo_reference   (or --quick for a smoke run)
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from benchmarks.common import argument_parser
from mrdiff.envs.maze_nav import MazeNavVecEnv
from mrdiff.rl.maze_policy import (
    MazePolicyConfig,
    evaluate_policy,
    held_out_pairs,
    train_maze_policy,
)
from mrdiff.rl.ppo import PPOConfig


class SB3MazeVecEnv(VecEnv):
    """MazeNavVecEnv as an SB3 VecEnv: same-step autoreset, terminal obs in the infos."""

    def __init__(self, vec: MazeNavVecEnv):
        self.vec = vec
        self._actions: np.ndarray | None = None
        super().__init__(vec.num_envs, vec.single_observation_space, vec.single_action_space)

    def reset(self) -> np.ndarray:
        obs, _ = self.vec.reset(seed=self._seeds[0])  # seed(s) sets seeds s, s+1, ...: use s
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.vec.step(self._actions)
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(terminated | truncated):
            infos[i] = {
                "terminal_observation": info["final_obs"][i],
                "TimeLimit.truncated": bool(truncated[i]),
                "is_success": bool(terminated[i]),
                "episode": {
                    "r": float(info["episode_return"][i]),
                    "l": int(info["episode_length"][i]),
                },
            }
        return obs, reward.astype(np.float32), terminated | truncated, infos

    def close(self) -> None:
        self.vec.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name, None)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        raise NotImplementedError(f"env_method({method_name!r}) is not supported")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(list(self._get_indices(indices)))


class SB3Agent:
    """What evaluate_policy needs of a policy: act(obs_tensor, deterministic) -> tensor."""

    def __init__(self, model: PPO):
        self.model = model

    def act(self, obs: torch.Tensor, *, deterministic: bool = True) -> torch.Tensor:
        action, _ = self.model.predict(obs.numpy(), deterministic=deterministic)
        return torch.as_tensor(action)


def train_sb3(config: MazePolicyConfig) -> tuple[PPO, float, int]:
    """SB3 PPO with our config's hyperparameters; returns model, train seconds, env-steps."""
    ppo = config.ppo
    rollout = config.num_envs * ppo.num_steps
    num_updates = ppo.total_steps // rollout
    lr = ppo.learning_rate

    # SB3 evaluates the schedule after each rollout (p = 1 - k/N for the k-th); ours uses
    # 1 - (k-1)/N, so shift by one update.
    def schedule(progress_remaining: float) -> float:
        return lr * min(1.0, progress_remaining + 1.0 / num_updates)

    env = SB3MazeVecEnv(MazeNavVecEnv(config.num_envs, config.env))
    model = PPO(
        "MlpPolicy", env, learning_rate=schedule, n_steps=ppo.num_steps,
        batch_size=rollout // ppo.num_minibatches, n_epochs=ppo.update_epochs,
        gamma=ppo.gamma, gae_lambda=ppo.gae_lambda, clip_range=ppo.clip_coef,
        normalize_advantage=ppo.norm_adv, ent_coef=ppo.ent_coef, vf_coef=ppo.vf_coef,
        max_grad_norm=ppo.max_grad_norm, seed=ppo.seed, device="cpu", verbose=0,
        policy_kwargs={"net_arch": {"pi": [ppo.hidden] * 2, "vf": [ppo.hidden] * 2},
                       "activation_fn": nn.Tanh, "log_std_init": ppo.init_log_std,
                       "ortho_init": True},
    )  # fmt: skip
    start = time.perf_counter()
    model.learn(total_timesteps=num_updates * rollout)
    return model, time.perf_counter() - start, model.num_timesteps


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--steps", type=int, default=300_000, help="env-steps per trainer")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-pairs", type=int, default=200)
    parser.add_argument("--quick", action="store_true", help="20k steps, 16 envs, 20 pairs")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.num_envs, args.eval_pairs = 20_000, 16, 20
    rollout = args.num_envs * PPOConfig.num_steps
    if args.steps < rollout:
        parser.error(f"--steps must be at least num_envs x 64 = {rollout}")
    budget = args.steps // rollout * rollout
    config = MazePolicyConfig(
        ppo=PPOConfig(total_steps=budget, seed=args.seed, torch_threads=1),
        num_envs=args.num_envs,
        eval_pairs=args.eval_pairs,
    )
    torch.set_num_threads(1)

    ours = train_maze_policy(config)
    ours_steps = ours["curve"]["step"][-1]
    rows = {
        "ours": {
            "success_rate": ours["held_out_success"],
            "mean_length": ours["held_out_mean_length"],
            "train_seconds": ours["wall_seconds"],
            "steps": ours_steps,
            "train_rolling_success": ours["curve"]["rolling_success"][-1],
        }
    }
    model, seconds, sb3_steps = train_sb3(config)
    starts, goals = held_out_pairs(config)
    evaluation = evaluate_policy(SB3Agent(model), config.env, starts, goals, seed=config.eval_seed)
    buffer = model.ep_success_buffer
    rows["sb3"] = {
        "success_rate": evaluation["success_rate"],
        "mean_length": evaluation["mean_length"],
        "train_seconds": seconds,
        "steps": sb3_steps,
        "train_rolling_success": float(np.mean(list(buffer)[-50:])) if buffer else 0.0,
    }
    for row in rows.values():
        row["steps_per_second"] = row["steps"] / row["train_seconds"]

    print(
        f"maze {config.env.maze!r}, {args.num_envs} envs x 64 steps per update, "
        f"{budget // rollout} updates = {budget:,} env-steps each, seed {args.seed}, "
        f"{len(starts)} held-out pairs, torch threads 1"
    )
    print(
        f"{'trainer':<8}{'held-out success':>18}{'mean length':>13}{'train success':>15}"
        f"{'env-steps':>11}{'train s':>9}{'steps/s':>9}"
    )
    for name, r in rows.items():
        print(
            f"{name:<8}{r['success_rate']:>18.3f}{r['mean_length']:>13.1f}"
            f"{r['train_rolling_success']:>15.3f}{r['steps']:>11,}{r['train_seconds']:>9.1f}"
            f"{r['steps_per_second']:>9,.0f}"
        )
    print("(train success: rolling success rate of the last 50 training episodes)")
    result = {"steps": budget, "num_envs": args.num_envs, "seed": args.seed,
              "eval_pairs": len(starts)}  # fmt: skip
    for name, r in rows.items():
        result.update({f"{name}_{key}": value for key, value in r.items()})
    print(json.dumps(result))


if __name__ == "__main__":
    main()
