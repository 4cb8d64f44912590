"""Temporal U-Net (Diffuser-style): 1-D convolutions over the horizon. Knows no diffusion.

Input x: [batch, horizon, state]; time t: [batch] ints; condition c: [batch, cond_dim]
(here (start, goal)). Output: [batch, horizon, state].
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["TemporalUnet", "check_horizon"]


def check_horizon(horizon: int, dim_mults: tuple[int, ...]) -> None:
    """A U-Net with L levels halves the horizon L - 1 times: it must divide by 2^(L-1)."""
    factor = 2 ** (len(dim_mults) - 1)
    if horizon < factor or horizon % factor:
        raise ValueError(
            f"horizon {horizon} cannot go through a U-Net with {len(dim_mults)} levels "
            f"(dim_mults {tuple(dim_mults)}): it must be a multiple of {factor}"
        )


class SinusoidalEmbedding(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10_000) * torch.arange(half, device=t.device) / (half - 1))
        angles = t.float()[:, None] * freqs[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ConvBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel: int, groups: int = 8):
        super().__init__(
            nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2),
            nn.GroupNorm(min(groups, c_out), c_out),
            nn.Mish(),
        )


class Upsample(nn.Sequential):
    """Double the horizon: nearest-neighbour repeat, then a convolution, not Diffuser's strided
    transposed convolution, which ripples the plans (docs/decisions.md, "Diffusion")."""

    def __init__(self, channels: int):
        super().__init__(
            nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv1d(channels, channels, 3, padding=1)
        )


class ResidualTemporalBlock(nn.Module):
    """Two conv blocks with the (time + condition) embedding added between them."""

    def __init__(self, c_in: int, c_out: int, embed_dim: int, kernel: int):
        super().__init__()
        self.first, self.second = ConvBlock(c_in, c_out, kernel), ConvBlock(c_out, c_out, kernel)
        self.embed = nn.Sequential(nn.Mish(), nn.Linear(embed_dim, c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, embedding: torch.Tensor) -> torch.Tensor:
        """x: [batch, channels, horizon], embedding: [batch, embed_dim]."""
        h = self.first(x) + self.embed(embedding)[:, :, None]
        return self.second(h) + self.skip(x)


class TemporalUnet(nn.Module):
    def __init__(
        self,
        *,
        horizon: int,
        state_dim: int,
        cond_dim: int,
        dim: int = 32,
        dim_mults: tuple[int, ...] = (1, 2, 4),
        kernel: int = 5,
    ):
        super().__init__()
        check_horizon(horizon, dim_mults)
        self.horizon, self.state_dim, self.cond_dim = horizon, state_dim, cond_dim
        widths = [state_dim, *(dim * m for m in dim_mults)]
        embed_dim = 4 * dim
        self.time_embedding = nn.Sequential(
            SinusoidalEmbedding(dim),
            nn.Linear(dim, embed_dim),
            nn.Mish(),
            nn.Linear(embed_dim, embed_dim),
        )
        self.cond_embedding = nn.Sequential(
            nn.Linear(cond_dim, embed_dim), nn.Mish(), nn.Linear(embed_dim, embed_dim)
        )
        pairs = list(zip(widths[:-1], widths[1:], strict=True))
        self.downs = nn.ModuleList()
        for level, (c_in, c_out) in enumerate(pairs):
            last = level == len(pairs) - 1
            self.downs.append(
                nn.ModuleList(
                    [
                        ResidualTemporalBlock(c_in, c_out, embed_dim, kernel),
                        ResidualTemporalBlock(c_out, c_out, embed_dim, kernel),
                        nn.Identity() if last else nn.Conv1d(c_out, c_out, 3, stride=2, padding=1),
                    ]
                )
            )
        mid = widths[-1]
        self.mid = nn.ModuleList(
            [
                ResidualTemporalBlock(mid, mid, embed_dim, kernel),
                ResidualTemporalBlock(mid, mid, embed_dim, kernel),
            ]
        )
        # Every level's skip is used, the full-resolution one included (Diffuser drops it):
        # it carries the inpainted start and goal to the output at full resolution.
        self.ups = nn.ModuleList()
        width = mid
        for level in reversed(range(len(pairs))):
            c_level = widths[level + 1]
            c_next = widths[level] if level > 0 else c_level
            self.ups.append(
                nn.ModuleList(
                    [
                        ResidualTemporalBlock(width + c_level, c_level, embed_dim, kernel),
                        ResidualTemporalBlock(c_level, c_next, embed_dim, kernel),
                        Upsample(c_next) if level > 0 else nn.Identity(),
                    ]
                )
            )
            width = c_next
        top = widths[1]
        self.final = nn.Sequential(ConvBlock(top, top, kernel), nn.Conv1d(top, state_dim, 1))

    def check_input(self, x: torch.Tensor) -> None:
        """A ValueError unless x is [batch, horizon, state] (forward's check, which a trace
        drops)."""
        if x.shape[1:] != (self.horizon, self.state_dim):
            raise ValueError(
                f"expected x of shape [batch, {self.horizon}, {self.state_dim}], got "
                f"{tuple(x.shape)}"
            )

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """x: [batch, horizon, state], t: [batch], cond: [batch, cond_dim] -> like x."""
        self.check_input(x)
        embedding = self.time_embedding(t) + self.cond_embedding(cond)
        h = x.transpose(1, 2)
        skips = []
        for first, second, down in self.downs:
            h = second(first(h, embedding), embedding)
            skips.append(h)
            h = down(h)
        for block in self.mid:
            h = block(h, embedding)
        for first, second, up in self.ups:
            h = first(torch.cat([h, skips.pop()], dim=1), embedding)
            h = up(second(h, embedding))
        return self.final(h).transpose(1, 2)
