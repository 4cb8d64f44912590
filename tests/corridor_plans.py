"""Hand plans of two cars down the paper maze's bottom outer corridor (y in [-15, -11.5]),
which several tests drive: on two lanes 1.5 m apart they run clean; on one lane, head-on,
they collide."""

import numpy as np

HORIZON = 120


def corridor_paths() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lane, other, head_on), each [HORIZON, 2]: 6 m east on y = -13.7, the same on
    y = -12.2, and 6 m west on y = -13.7, each eased from rest to rest."""
    fraction = np.clip((np.arange(HORIZON) - 5) / 100, 0, 1)
    ease = fraction * fraction * (3 - 2 * fraction)
    lane = np.c_[-10 + 6 * ease, np.full(HORIZON, -13.7)]
    other = np.c_[-10 + 6 * ease, np.full(HORIZON, -12.2)]
    head_on = np.c_[-4 - 6 * ease, np.full(HORIZON, -13.7)]
    return lane, other, head_on
