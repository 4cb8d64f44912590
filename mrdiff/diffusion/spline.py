"""A clamped uniform B-spline in time: K control points -> H states, a fixed linear map.

With `DiffusionConfig.knots = K` the network denoises K control points [K, 2] instead of H
states (as Motion Planning Diffusion parameterises its trajectories): a plan is
smooth by construction, so no step can jump next to an inpainted end. The spline is clamped,
so it starts on its first control point and ends on its last one: inpainting the start and
goal there makes the plan's first and last states exact. Gradients of anything computed on
the states (the value guide, the wall term) reach the control points through the same map.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["bspline_basis", "fit_control_points", "acceleration_smoother", "greville_abscissae"]


def bspline_basis(n_control: int, horizon: int, degree: int = 3) -> torch.Tensor:
    """B [H, K]: the H states at evenly spaced times are B @ control points [K, ...].

    Cox-de Boor recursion on the clamped uniform knot vector (degree + 1 repeated knots at
    either end). Each row sums to 1; row 0 is e_0 and row H-1 is e_{K-1}.
    """
    if n_control < degree + 1:
        raise ValueError(
            f"a degree-{degree} B-spline needs at least {degree + 1} control points, "
            f"got knots = {n_control}"
        )
    if horizon < 2:
        raise ValueError(f"horizon must be >= 2, got {horizon}")
    interior = np.linspace(0.0, 1.0, n_control - degree + 1)
    knots = np.r_[np.zeros(degree), interior, np.ones(degree)]
    # Half-open knot spans miss u = 1: evaluate just inside it, then set that row exactly.
    u = np.minimum(np.linspace(0.0, 1.0, horizon), 1.0 - 1e-12)
    basis = ((knots[:-1] <= u[:, None]) & (u[:, None] < knots[1:])).astype(float)
    for p in range(1, degree + 1):
        nxt = np.zeros((horizon, len(knots) - p - 1))
        for i in range(len(knots) - p - 1):
            left = knots[i + p] - knots[i]
            right = knots[i + p + 1] - knots[i + 1]
            if left > 0:
                nxt[:, i] += (u - knots[i]) / left * basis[:, i]
            if right > 0:
                nxt[:, i] += (knots[i + p + 1] - u) / right * basis[:, i + 1]
        basis = nxt
    basis[-1] = np.eye(n_control)[-1]
    return torch.tensor(basis, dtype=torch.float32)


def greville_abscissae(n_control: int, degree: int = 3) -> torch.Tensor:
    """[K] times in [0, 1] of the control points: the spline with control points
    a + b * greville is the line a + b u, so constant velocity, exactly."""
    interior = np.linspace(0.0, 1.0, n_control - degree + 1)
    knots = np.r_[np.zeros(degree), interior, np.ones(degree)]
    windows = np.lib.stride_tricks.sliding_window_view(knots[1:-1], degree)
    return torch.tensor(windows.mean(axis=1), dtype=torch.float32)


def fit_control_points(
    basis: torch.Tensor, states: torch.Tensor, *, start_points: int = 1, goal_points: int = 1
) -> torch.Tensor:
    """Least-squares control points [B, K, D] of states [B, H, D], with the first
    `start_points` control points fixed to the first state and the last `goal_points` to the
    last state (2: the spline is at rest there), so the fit keeps both ends exactly."""
    first, last = states[:, :1], states[:, -1:]
    start_weight = basis[:, :start_points].sum(-1, keepdim=True)
    goal_weight = basis[:, -goal_points:].sum(-1, keepdim=True)
    ends = start_weight * first + goal_weight * last
    inner = basis[:, start_points:-goal_points].double()
    solution = torch.linalg.lstsq(inner.expand(len(states), *inner.shape), (states - ends).double())
    fixed_start = first.expand(-1, start_points, -1)
    fixed_goal = last.expand(-1, goal_points, -1)
    return torch.cat([fixed_start, solution.solution.float(), fixed_goal], dim=1)


def acceleration_smoother(
    basis: torch.Tensor, tau: float, *, start_points: int = 1, goal_points: int = 1
) -> torch.Tensor:
    """S [K, K]: control points p -> the q that minimises ||q - p||^2 + tau ||a(q)||^2, with
    a(q) the second differences of the H states B q (their accelerations per step^2) and the
    first `start_points` and last `goal_points` control points (the inpainted ends) fixed.

    Free rows f, fixed rows e: q_f = (I + tau A_f'A_f)^-1 (p_f - tau A_f'A_e p_e), A = D2 B.
    Second differences vanish on constants, so S keeps constants (S 1 = 1) and commutes with
    a per-dimension affine normalisation; a plan of constant velocity is kept as it is."""
    n_control = basis.shape[1]
    if tau < 0:
        raise ValueError(f"the smoothing tau must be >= 0, got {tau}")
    if start_points + goal_points >= n_control:
        raise ValueError(
            f"{start_points} + {goal_points} fixed control points leave none of {n_control} free"
        )
    b = basis.double()
    accel = b[2:] - 2 * b[1:-1] + b[:-2]  # [H-2, K]
    free = torch.zeros(n_control, dtype=torch.bool)
    free[start_points : n_control - goal_points] = True
    a_free, a_fixed = accel[:, free], accel[:, ~free]
    inverse = torch.linalg.inv(torch.eye(int(free.sum()), dtype=b.dtype) + tau * a_free.T @ a_free)
    smoother = torch.eye(n_control, dtype=b.dtype)  # the fixed rows: kept as they are
    rows = free.nonzero().squeeze(1)
    smoother[rows[:, None], free.nonzero().T] = inverse
    smoother[rows[:, None], (~free).nonzero().T] = -tau * inverse @ a_free.T @ a_fixed
    return smoother.float()
