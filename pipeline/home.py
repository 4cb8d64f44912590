"""Where mrdiff keeps its local state (docs/architecture.md, "Local state").

Everything lives under one home directory: ``$MRDIFF_HOME``, else ``<repo root>/.mrdiff``.
Paths are resolved at call time, not import time, so a test or a deployment can point
``MRDIFF_HOME`` elsewhere before the first materialisation.
"""

import os
from pathlib import Path

# The repository root is the parent of the pipeline package (the editable install keeps it).
REPO_ROOT = Path(__file__).resolve().parent.parent


def _ensure(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def mrdiff_home() -> Path:
    """``$MRDIFF_HOME``, else ``<repo root>/.mrdiff``; absolute, created on demand."""
    env = os.environ.get("MRDIFF_HOME", "").strip()
    home = Path(env).expanduser() if env else REPO_ROOT / ".mrdiff"
    return _ensure(home.resolve())


def dagster_home() -> Path:
    """``$DAGSTER_HOME``, else ``$MRDIFF_HOME/dagster``; created on demand."""
    env = os.environ.get("DAGSTER_HOME", "").strip()
    return _ensure(Path(env).expanduser().resolve() if env else mrdiff_home() / "dagster")


def store_root() -> Path:
    """Root of the versioned asset store, ``<home>/store``."""
    return _ensure(mrdiff_home() / "store")


def mlflow_tracking_uri() -> str:
    """``$MLFLOW_TRACKING_URI`` when set (a tracking server), else an absolute sqlite URI.

    MLflow 3 falls back to ``sqlite:///mlflow.db`` relative to the working directory, which
    scatters databases around; the local default here is always absolute.
    """
    env = os.environ.get("MLFLOW_TRACKING_URI", "").strip()
    if env:
        return env
    return f"sqlite:///{mrdiff_home() / 'mlflow.db'}"


def mlflow_artifact_root() -> str:
    """Artifact root for local tracking, ``<home>/mlartifacts``, as an absolute file URI."""
    return _ensure(mrdiff_home() / "mlartifacts").as_uri()
