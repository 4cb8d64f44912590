"""Driving a grid plan by its order of visits instead of its clock (an action dependency graph,
Hoenig et al. 2019), within the car's acceleration limits.

A conflict-free grid plan says, for every cell, in which order robots pass it. Each robot
follows its own (smoothed) path at its own speed, and may go past the waypoint before a
cell only once the robot that visits that cell before it has reached the cell after it. Time
runs in control periods: each robot takes the largest speed, within one acceleration step of
the last and the speed caps of its path, from which it can still brake to a stop before the
first point it may not pass yet (its goal at the latest). The order of visits has no cycle,
so no robot waits forever; a plan that does not arrive within the horizon stops where it is.
"""

from __future__ import annotations

import numpy as np

from mrdiff.coordination.accel_timing import turn_speed_cap
from mrdiff.coordination.retiming import RetimingConfig

__all__ = ["visit_dependencies", "drive_in_order", "speed_caps"]

CAP_QUANTUM = 0.02
"""Arc-length spacing (m) of a path's speed caps."""


def speed_caps(path: np.ndarray, arc: np.ndarray, retiming: RetimingConfig) -> np.ndarray:
    """The speed cap [2, M] (arc length, speed in m/s) along the polyline path [K, 2] with
    arc lengths arc [K], for `drive_in_order`: the car's top speed, lowered where the path's
    turn would ask more than the planned lateral acceleration, never below one quantum a
    period (so that every robot can move)."""
    dt = retiming.control_period
    top = int(retiming.limits.top_speed * dt / CAP_QUANTUM)
    lateral = retiming.planned_lateral * dt**2
    along = np.arange(0.0, arc[-1] + CAP_QUANTUM, CAP_QUANTUM)
    cap = turn_speed_cap(path, arc, along, CAP_QUANTUM, top, lateral) * CAP_QUANTUM / dt
    return np.stack([along, np.maximum(cap, CAP_QUANTUM / dt)])


def visit_dependencies(cells: list[list[tuple]]) -> list[list[tuple[int, int, int]]]:
    """For each robot i, the conditions (j, m, k) under which it may pass its waypoint k - 1:
    robot j has reached its waypoint m. Robot i's waypoints are its start (0), its distinct
    cells in order (1, 2, ...) and its goal; cells[i][t] is its cell at grid step t of a
    conflict-free plan. Visits of a cell are ordered by grid step: the next visitor may not
    pass the waypoint before the cell until the last one has reached the cell after it."""
    visits: dict[tuple, list[tuple[int, int, int, int]]] = {}
    for robot, path in enumerate(cells):
        index, t = 0, 0
        while t < len(path):
            arrive = t
            while t + 1 < len(path) and path[t + 1] == path[t]:
                t += 1
            visits.setdefault(path[arrive], []).append((arrive, t, robot, index))
            index, t = index + 1, t + 1
    needs: list[list[tuple[int, int, int]]] = [[] for _ in cells]
    for order in visits.values():
        order.sort()
        for (_, _, before, k_before), (_, _, after, k_after) in zip(order, order[1:], strict=False):
            if before != after:
                needs[after].append((before, k_before + 2, k_after + 1))
    return needs


def drive_in_order(
    arcs: list[np.ndarray],
    caps: list[np.ndarray],
    needs: list[list[tuple[int, int, int]]],
    *,
    horizon: int,
    accel: float,
    dt: float,
) -> np.ndarray:
    """Arc length [N, H] of each robot over time. arcs[i] [K_i + 1]: the arc length of each of
    robot i's waypoints along its path (the last is its goal); caps[i]: a function's samples
    (arc length [M], speed [M]) as an array [2, M], the speed cap along the path; needs:
    `visit_dependencies`. Speeds change by at most accel dt a period, from rest."""
    n = len(arcs)
    # Braking in whole periods needs about v dt / 2 more than v^2 / 2a: the envelope plans
    # with 0.8 of the acceleration.
    caps = [_braking_envelope(cap, 0.8 * accel) for cap in caps]
    s, v = np.zeros(n), np.zeros(n)
    reached = [np.zeros(len(a), dtype=bool) for a in arcs]
    out = np.zeros((n, horizon))
    for t in range(1, horizon):
        for i in range(n):
            reached[i] |= arcs[i] <= s[i] + 1e-9
        for i in range(n):
            stop = arcs[i][-1]
            for j, m, k in needs[i]:
                if not reached[j][min(m, len(arcs[j]) - 1)]:
                    stop = min(stop, arcs[i][k - 1])
            room = stop - s[i]
            if room <= 0:
                v[i] = 0.0
                continue
            cap = float(np.interp(s[i], caps[i][0], caps[i][1]))
            # The largest speed from which the robot still brakes to rest before `stop`.
            brake = accel * dt * (np.sqrt(1 + 8 * room / (accel * dt**2)) - 1) / 2
            speed = min(v[i] + accel * dt, cap, brake, room / dt)
            v[i] = max(speed, v[i] - accel * dt, 0.0)
            s[i] = min(s[i] + v[i] * dt, stop)
        out[:, t] = s
    return out


def _braking_envelope(cap: np.ndarray, accel: float) -> np.ndarray:
    """The cap [2, M] (arc, speed) lowered so that from each point the car can brake to every
    later point's cap: v(s) <= sqrt(v(s')^2 + 2 a (s' - s)) for s' > s."""
    along, speed = cap[0], cap[1].copy()
    for k in range(len(speed) - 2, -1, -1):
        speed[k] = min(speed[k], np.sqrt(speed[k + 1] ** 2 + 2 * accel * (along[k + 1] - along[k])))
    return np.stack([along, speed])
