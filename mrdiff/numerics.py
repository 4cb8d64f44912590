"""CPU floating-point settings the stages share."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["subnormals_flushed", "torch_threads"]


@contextlib.contextmanager
def subnormals_flushed() -> Iterator[None]:
    """torch flushes subnormal floats to zero inside, and stops on the way out.

    The set critic's radial basis exp(-(d - c)^2 / w^2) of robots several metres apart, and
    its gradient, fall into float32's subnormal range (below 1.2e-38), where x86 arithmetic
    is many times slower. Flushed to zero, MAPPO trains 1.19x and a MAPPO-guided plan samples
    1.15x faster, with the same weights and plans to the bit (docs/decisions.md). torch has
    no getter for the setting, so it is left off afterwards, torch's default.
    """
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


@contextlib.contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """torch's intra-op thread count is `threads` inside and what it was on the way out."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
