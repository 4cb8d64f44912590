"""CPU floating-point settings the stages share."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["cap_torch_threads", "flush_subnormals", "torch_threads"]


def flush_subnormals() -> None:
    """Have torch flush subnormal floats to zero from now on, in this process.

    The set critic's radial basis exp(-(d - c)^2 / w^2) of robots several metres apart, and
    its gradient, fall into float32's subnormal range (below 1.2e-38), where x86 arithmetic
    is slow; flushed, the plans are the same to the bit. It stays on: switching it off again
    slows the process's later work (docs/decisions.md, "Close to the hardware").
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


def cap_torch_threads(limit: int) -> None:
    """Make ``torch.set_num_threads(n)`` set min(n, limit) in this process from now on, and
    set the limit now: for a process that shares the cores with others (a dask worker, a
    test worker), since the stages set their own thread counts."""
    set_threads = torch.set_num_threads
    if getattr(set_threads, "capped_at", None) is None:

        def capped(threads: int) -> None:
            set_threads(max(1, min(int(threads), capped.capped_at)))

        torch.set_num_threads = capped
    torch.set_num_threads.capped_at = limit
    torch.set_num_threads(limit)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # only allowed before torch's first parallel work
        pass
