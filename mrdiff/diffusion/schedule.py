"""The DDPM noise schedule: betas, the forward marginal and one reverse step.

Computed in float64 and stored as float32 tensors. Equation numbers are the paper's:
(fwd) q(tau_t | tau_0) = N(sqrt(abar_t) tau_0, (1 - abar_t) I)
(rev) mu = 1/sqrt(alpha_t) (tau_t - (1 - alpha_t)/sqrt(1 - abar_t) eps), Sigma_t
(guided) tau_t-1 ~ N(mu + lambda Sigma_t grad V, Sigma_t)            (Algorithm 1)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

__all__ = ["NoiseSchedule", "StepOutput", "ScheduleKind"]

ScheduleKind = Literal["linear", "cosine"]


def _betas(kind: str, n_steps: int) -> np.ndarray:
    if kind == "linear":
        # DDPM's 1e-4 .. 0.02 over 1000 steps, rescaled to n_steps (as in improved DDPM).
        scale = 1000 / n_steps
        betas = np.linspace(scale * 1e-4, scale * 0.02, n_steps, dtype=np.float64)
        return np.clip(betas, 0, 0.999)  # below ~20 steps the rescaled range passes 1
    if kind == "cosine":
        s = 0.008
        t = np.linspace(0, n_steps, n_steps + 1, dtype=np.float64) / n_steps
        abar = np.cos((t + s) / (1 + s) * math.pi / 2) ** 2
        return np.clip(1 - abar[1:] / abar[:-1], 0, 0.999)
    raise ValueError(f"unknown schedule kind {kind!r}; accepted: 'linear', 'cosine'")


@dataclass
class StepOutput:
    """One reverse step: the sample tau_t-1, the mean it was drawn around, pred tau_0."""

    prev_sample: torch.Tensor
    mean: torch.Tensor
    pred_x0: torch.Tensor


class NoiseSchedule:
    """Betas and derived quantities for n_steps diffusion steps (t = 0 .. n_steps - 1)."""

    def __init__(self, n_steps: int = 256, kind: ScheduleKind = "cosine"):
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        self.kind = kind
        self._fill(_betas(kind, n_steps))

    def respaced(self, times: np.ndarray) -> NoiseSchedule:
        """The schedule of a sampler that visits only `times` (increasing): its step k goes
        from abar at times[k] to abar at times[k - 1] (1 before times[0], a last step without
        noise), so every visited step keeps its noise level and the posterior spans the
        skipped steps (the respacing of improved DDPM). Index it by k, the network by times[k]."""
        times = np.asarray(times)
        if times.ndim != 1 or len(times) == 0 or times[0] < 0 or (np.diff(times) <= 0).any():
            raise ValueError(f"times must be non-negative and increasing, got {times.tolist()}")
        if times[-1] >= self.n_steps:
            raise ValueError(f"times must lie below n_steps = {self.n_steps}, got {times[-1]}")
        abar = self._abar[times]
        out = NoiseSchedule.__new__(NoiseSchedule)
        out.kind = self.kind
        out._fill(1.0 - abar / np.append(1.0, abar[:-1]))
        return out

    def _fill(self, betas: np.ndarray) -> None:
        n_steps = len(betas)
        alphas = 1.0 - betas
        abar = np.cumprod(alphas)
        abar_prev = np.append(1.0, abar[:-1])
        # Posterior q(tau_t-1 | tau_t, tau_0): its variance is the paper's Sigma_t.
        variance = betas * (1.0 - abar_prev) / (1.0 - abar)
        self.n_steps, self._abar = n_steps, abar
        as32 = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        self.betas, self.alphas = as32(betas), as32(alphas)
        self.alphas_cumprod, self.alphas_cumprod_prev = as32(abar), as32(abar_prev)
        self.sqrt_abar, self.sqrt_one_minus_abar = as32(np.sqrt(abar)), as32(np.sqrt(1 - abar))
        self.posterior_variance = as32(variance)
        self.coef_x0 = as32(betas * np.sqrt(abar_prev) / (1.0 - abar))
        self.coef_xt = as32((1.0 - abar_prev) * np.sqrt(alphas) / (1.0 - abar))

    @staticmethod
    def _at(values: torch.Tensor, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """values[t] shaped to broadcast over a batch like `like` [B, ...]."""
        return values[t].reshape(-1, *([1] * (like.dim() - 1)))

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """(fwd) tau_t = sqrt(abar_t) tau_0 + sqrt(1 - abar_t) eps, t: [B] ints."""
        return (
            self._at(self.sqrt_abar, t, x0) * x0 + self._at(self.sqrt_one_minus_abar, t, x0) * noise
        )

    def predict_x0(self, x_t: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        return (x_t - self._at(self.sqrt_one_minus_abar, t, x_t) * eps) / self._at(
            self.sqrt_abar, t, x_t
        )

    def noise_from_x0(self, x_t: torch.Tensor, t: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
        """The eps that, with x_t, gives back x0 (the inverse of predict_x0)."""
        return (x_t - self._at(self.sqrt_abar, t, x_t) * x0) / self._at(
            self.sqrt_one_minus_abar, t, x_t
        )

    def v_target(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """v = sqrt(abar_t) eps - sqrt(1 - abar_t) tau_0 (Salimans and Ho 2022)."""
        return (
            self._at(self.sqrt_abar, t, x0) * noise - self._at(self.sqrt_one_minus_abar, t, x0) * x0
        )

    def noise_from_v(self, x_t: torch.Tensor, t: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """eps = sqrt(abar_t) v + sqrt(1 - abar_t) x_t (from the forward marginal and v)."""
        return (
            self._at(self.sqrt_abar, t, x_t) * v + self._at(self.sqrt_one_minus_abar, t, x_t) * x_t
        )

    def posterior_mean(self, x0: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Mean of q(tau_t-1 | tau_t, tau_0); with tau_0 predicted from eps it is (rev)."""
        return self._at(self.coef_x0, t, x_t) * x0 + self._at(self.coef_xt, t, x_t) * x_t

    def step(
        self,
        eps: torch.Tensor,
        t: int,
        x_t: torch.Tensor,
        *,
        noise: torch.Tensor | None = None,
        guide_gradient: torch.Tensor | None = None,
        clip_x0: float | None = None,
        x0_guide: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> StepOutput:
        """One reverse step from tau_t with predicted noise eps.

        1. tau_0 from eps (optionally clipped to [-clip_x0, clip_x0], as Diffuser does);
        2. mu from the posterior (equal to (rev) when nothing is clipped);
        3. guided mean mu + Sigma_t * guide_gradient (the gradient already scaled by lambda);
           or, with x0_guide, tau_0 shifted by x0_guide(tau_0) before step 2 (the guide
           sees the predicted clean plan, and its shift is not damped by Sigma_t);
        4. tau_t-1 = mean + sqrt(Sigma_t) z, with no noise at the last step t = 0.
        """
        tt = torch.full((x_t.shape[0],), t, dtype=torch.long)
        pred_x0 = self.predict_x0(x_t, tt, eps)
        if clip_x0 is not None:
            pred_x0 = pred_x0.clamp(-clip_x0, clip_x0)
        if x0_guide is not None:
            pred_x0 = pred_x0 + x0_guide(pred_x0)
        mean = self.posterior_mean(pred_x0, x_t, tt)
        variance = self.posterior_variance[t]
        if guide_gradient is not None:
            mean = mean + variance * guide_gradient
        if t == 0:
            return StepOutput(mean, mean, pred_x0)
        if noise is None:
            noise = torch.randn_like(x_t)
        return StepOutput(mean + variance.sqrt() * noise, mean, pred_x0)
