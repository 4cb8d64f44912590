"""Environments: single-car maze navigation (Gymnasium) and N-car formation (PettingZoo)."""

import gymnasium as gym

from mrdiff.envs.maze_nav import MazeNavConfig, MazeNavEnv, MazeNavVecEnv

__all__ = ["MazeNavConfig", "MazeNavEnv", "MazeNavVecEnv"]

if "mrdiff/MazeNav-v0" not in gym.registry:
    gym.register(id="mrdiff/MazeNav-v0", entry_point="mrdiff.envs.maze_nav:MazeNavEnv")
