"""The Dagster code location of mrdiff (workspace.yaml loads this module)."""

from pipeline.definitions import defs

__all__ = ["defs"]
