"""Helpers the env configs share."""

from __future__ import annotations

import dataclasses
from typing import TypeVar

C = TypeVar("C")


def with_overrides(config_type: type[C], config: C | None, overrides: dict, *, what: str) -> C:
    """`config` (or the defaults) with keyword overrides; unknown keys raise ValueError."""
    accepted = {f.name for f in dataclasses.fields(config_type)}
    unknown = set(overrides) - accepted
    if unknown:
        raise ValueError(f"unknown {what} options {sorted(unknown)}; accepted: {sorted(accepted)}")
    return dataclasses.replace(config or config_type(), **overrides)


def single_threaded(config: C) -> C:
    """The config with a one-thread simulator: a single env steps one world."""
    return dataclasses.replace(config, sim=dataclasses.replace(config.sim, nthread=1))
