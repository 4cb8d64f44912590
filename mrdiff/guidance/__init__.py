"""Guides for the diffusion sampler, one module per term and a guide that sums them.

config      GuidanceConfig: the space, window, ascent and clip, and each term's weight
guide       Guide (a weighted sum of terms), JointGuide (the terms of a config's weights)
value       the MAPPO critic's value of the joint plan
clearance   the walls
separation  the other robots' plans
place       the other robots' starts and goals
"""

from mrdiff.guidance.config import GuidanceConfig, GuidanceSpace
from mrdiff.guidance.guide import Guide, JointGuide, Term, clip_per_state

__all__ = ["GuidanceConfig", "GuidanceSpace", "Guide", "JointGuide", "Term", "clip_per_state"]
