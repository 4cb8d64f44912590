"""Can a team reach the formation task's goal at all? A scripted go-to-goal team, per size.

Every car of the formation env (the paper profile's task: targets 2-35 m away, crowded to
spread starts, success when every robot is within 0.5 m of its place at the target, 200
steps) steers by pure pursuit straight at its own goal, full turn when the goal is behind,
with a speed proportional to the distance left. It does not avoid the other cars. Prints
per team size the success rate over --episodes seeded episodes (MAPPO's evaluation seed),
with its 95 % Wilson interval, and the mean episode length: a bound on what success
rate needs more than driving straight, not on what a policy can reach.

Run: .venv/bin/python -m benchmarks.studies.formation_oracle [--sizes 4 8 16] [--episodes 128]
"""

from __future__ import annotations

import json

import numpy as np

from benchmarks.common import argument_parser
from mrdiff.envs.formation import FormationVecEnv
from mrdiff.evaluation.stats import wilson_interval
from mrdiff.rl.mappo import MappoConfig
from mrdiff.sim.car import CarGeometry

LOOKAHEAD = (0.3, 1.5)
"""Pure pursuit's distance to the goal is clipped to this range (m): far goals do not
flatten the turn, near ones do not make it violent."""


def go_to_goal(states: np.ndarray, goals: np.ndarray, geometry: CarGeometry) -> np.ndarray:
    """Actions [..., 2] steering each car (states [..., >= 3]) straight at goals [..., 2]."""
    yaw = states[..., 2]
    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    rear = states[..., :2] - 0.5 * geometry.wheelbase * heading
    to_goal = goals - rear
    distance = np.linalg.norm(to_goal, axis=-1)
    alpha = np.arctan2(to_goal[..., 1], to_goal[..., 0]) - yaw
    alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
    reach = np.clip(distance, *LOOKAHEAD)
    delta = np.arctan(2 * geometry.wheelbase * np.sin(alpha) / reach)
    delta = np.where(np.abs(alpha) > np.pi / 2, np.sign(alpha) * geometry.max_steer, delta)
    speed = np.clip(distance - 0.05, 0, geometry.top_speed) * np.clip(np.cos(alpha), 0.2, 1)
    return np.stack([speed / geometry.top_speed, delta / geometry.max_steer], axis=-1)


def run(n: int, episodes: int, seed: int) -> dict:
    config = MappoConfig()
    env_config = config.team_env(n)  # 4 robots: the paper cross
    vec = FormationVecEnv(episodes, env_config)
    vec.reset(seed=seed)
    done = np.zeros(episodes, dtype=bool)
    success = np.zeros(episodes, dtype=bool)
    length = np.zeros(episodes)
    for _ in range(env_config.max_steps):
        goals = vec.targets[:, None, :] + vec.offsets
        actions = go_to_goal(vec.sim.states(), goals, vec.sim.geometry)
        *_, terminated, truncated, info = vec.step(actions)
        new = (terminated | truncated) & ~done
        if new.any():
            success[new] = terminated[new]
            length[new] = info["episode_length"][new]
            done |= new
        if done.all():
            break
    count = int(success.sum())
    return {
        "n": n,
        "success": count / episodes,
        "interval": wilson_interval(count, episodes),
        "mean_length": float(length.mean()),
    }


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 8, 16])
    parser.add_argument("--episodes", type=int, default=128)
    args = parser.parse_args()
    seed = MappoConfig().eval_seed
    rows = []
    for n in args.sizes:
        row = run(n, args.episodes, seed)
        rows.append(row)
        low, high = row["interval"]
        print(
            f"{n:>2} robots: success {100 * row['success']:5.1f} % [{100 * low:.0f},"
            f" {100 * high:.0f}]  mean length {row['mean_length']:5.1f} steps",
            flush=True,
        )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
