"""CPU floating-point settings the stages share."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["flush_subnormals", "torch_threads"]


def flush_subnormals() -> None:
    """Have torch flush subnormal floats to zero from now on, in this process.

    The set critic's radial basis exp(-(d - c)^2 / w^2) of robots several metres apart, and
    its gradient, fall into float32's subnormal range (below 1.2e-38), where x86 arithmetic
    is many times slower. Flushed to zero, the critic's features with their gradient take
    1.2-1.3x less time and MAPPO-guided plans sample 1.14x faster, with the same plans to the
    bit (docs/decisions.md). The setting is left on: switching it off again
    (`torch.set_flush_denormal(False)`) made later diffusion training 1.1-1.35x slower than
    in a process that never touched it.
    """
    torch.set_flush_denormal(True)


@contextlib.contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """torch's intra-op thread count is `threads` inside and what it was on the way out."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
