"""Acceleration-limited timing of one robot along its path, keeping apart from fixed robots.

Dynamic programming over (t, arc length, speed) on a lattice where one arc-length quantum q
is the distance an acceleration `a` changes a step by in one period: q = a dt^2. A robot at
grid point m with step v quanta moves to m + v' with v' in {v - 1, v, v + 1}, so every
step's speed change, from rest at the start, is at most a (and, when `stop_at_goal`, the
last step's too: it arrives at rest). Speeds are capped by the top speed, and at each point
by the lateral limit over the path's turn there (`turn_speed_cap`). The cost of
being at arc s at t is (s - s_plan(t))^2, the lag behind or lead on the plan's own timing,
so a robot nothing blocks keeps the nearest timing its car can drive.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

__all__ = ["accel_timing_index", "turn_speed_cap"]


def turn_speed_cap(
    path: np.ndarray, arc: np.ndarray, s: np.ndarray, quantum: float, top: int, lateral: float
) -> np.ndarray:
    """[M]: the largest step (in quanta, <= top) at each arc length s [M] for which the turn
    across two steps stays within the lateral limit: a step of v quanta turns by the heading
    change theta of the polyline path [H, 2] (arc lengths arc [H]) between s - v q and
    s + v q (and half a segment more), and the lateral acceleration 2 (v q / dt)
    sin(theta / 2) / dt must stay within `lateral` (given in m per period squared: a_lat
    dt^2)."""
    step = np.diff(path, axis=0)
    length = np.linalg.norm(step, axis=-1)
    keep = length > 1e-6
    cap = np.full(len(s), top)
    if keep.sum() < 2:
        return cap
    heading = np.unwrap(np.arctan2(step[keep, 1], step[keep, 0]))
    middle = (arc[:-1] + length / 2)[keep]
    # The largest turn within a window: the range of the heading over it, on a fine grid.
    # The heading is known at segment midpoints, so the window reaches half a segment
    # further: a corner of the polyline turns fully within it.
    fine = np.linspace(0.0, arc[-1], max(2, int(arc[-1] / (quantum / 2)) + 1))
    fine_heading = np.interp(fine, middle, heading)
    pad = length[keep].max() / 2
    for v in range(1, top + 1):
        reach = max(1, int(np.ceil((v * quantum + pad) / (fine[1] - fine[0]))))
        high = maximum_filter1d(fine_heading, 2 * reach + 1, mode="nearest")
        low = minimum_filter1d(fine_heading, 2 * reach + 1, mode="nearest")
        turn = np.interp(s, fine, high - low)
        too_fast = 2 * v * quantum * np.sin(np.minimum(turn, np.pi) / 2) > lateral
        cap[too_fast & (cap >= v)] = v - 1
    return cap


def accel_timing_index(
    lag: np.ndarray, speed_cap: np.ndarray, *, stop_at_goal: bool
) -> np.ndarray | None:
    """Grid index [H] of each t on the cheapest timing, or None when none exists.

    lag [H, M + 1]: the cost of being at grid point m at t (inf where blocked); speed_cap
    [M + 1]: the largest step (in quanta) allowed at each point. From point 0 at rest at
    t = 0 to point M at t = H - 1, the step changing by at most one quantum per period."""
    horizon, size = lag.shape
    top = int(speed_cap.max(initial=0))
    if top < 1:
        return None
    speeds = np.arange(top + 1)
    m = np.arange(size)
    # A step of v' quanta reaches m from m - v'; out of range reads the padding column.
    source_m = np.where(m[None] >= speeds[:, None], m[None] - speeds[:, None], size)
    changes = np.array([-1, 0, 1])  # v' - v
    source_v = speeds[None] - changes[:, None]  # [3, V]
    valid_v = (source_v >= 0) & (source_v <= top)
    capped = speeds[:, None] > np.minimum(
        speed_cap[None], speed_cap[np.minimum(source_m, size - 1)]
    )
    # costs' last column is padding that stays inf: a step from out of range, or from a speed
    # outside [0, top], reads it through one flat index per (change, v', m').
    costs = np.full((top + 1, size + 1), np.inf)
    costs[0, 0] = lag[0, 0]
    flat = np.where(
        valid_v[:, :, None], np.clip(source_v, 0, top)[:, :, None] * (size + 1) + source_m, size
    )  # [3, V, M + 1]
    blocked = np.where(capped, np.inf, 0.0)  # added: exact, and inf where capped
    choice = np.zeros((horizon, top + 1, size), dtype=np.int8)
    for t in range(1, horizon):
        arriving = costs.take(flat)  # [3, V, M + 1]
        best = arriving.argmin(axis=0)
        costs[:, :size] = arriving.min(axis=0) + lag[t][None] + blocked
        choice[t] = best
    last = costs[: 2 if stop_at_goal else top + 1, size - 1]
    if not np.isfinite(last).any():
        return None
    v, point = int(np.argmin(last)), size - 1
    index = np.empty(horizon, dtype=int)
    index[-1] = point
    for t in range(horizon - 1, 0, -1):
        previous_v = v - int(changes[choice[t, v, point]])
        point -= v
        v = previous_v
        index[t - 1] = point
    if index[0] != 0 or v != 0:
        raise AssertionError("the timing search traced back to a wrong start")
    return index
