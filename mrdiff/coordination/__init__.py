"""Collision-free coordination of robots that plan with one single-robot diffusion model.

collisions  whether a joint plan is collision-free (states and steps), the field's measure;
prioritized robots sampled one after another, each guided away from the fixed earlier plans;
retiming    robots re-timed along their own paths in priority order (path-velocity).
"""
