"""Bounded number types for the config dataclasses.

A field typed ``Count`` says in its type what it accepts. The Dagster stage configs are
derived from the dataclasses (``pipeline/defaults.py``) and check these bounds before a run
starts; the dataclasses' own ``__post_init__`` checks stay the library's guard, and cover
what one field's bound cannot (one field against another).
"""

from typing import Annotated

from annotated_types import Ge, Gt, Le, Lt

Count = Annotated[int, Ge(1)]
"""A number of things or steps, at least one."""
NonNegativeInt = Annotated[int, Ge(0)]
"""A seed, or a count where 0 means none (restarts, MuJoCo's threads: 0 is every core)."""
Positive = Annotated[float, Gt(0)]
"""A length, rate, weight or period that must be above 0."""
NonNegative = Annotated[float, Ge(0)]
"""A weight or length where 0 is allowed (0: off)."""
Share = Annotated[float, Ge(0), Le(1)]
"""A fraction in [0, 1]."""
OpenShare = Annotated[float, Ge(0), Lt(1)]
"""A fraction in [0, 1): a decay or a warm-up share that must leave something."""
Discount = Annotated[float, Gt(0), Le(1)]
"""A factor in (0, 1], as PPO's gamma and GAE lambda."""

__all__ = ["Count", "Discount", "Ge", "Gt", "Le", "Lt", "NonNegative", "NonNegativeInt"]
__all__ += ["OpenShare", "Positive", "Share"]
