"""MLflow tracking: where runs go and what identifies them (no Lightning, no torch).

Every stage that logs to MLflow uses :func:`tracking_uri` (an explicit URI, never MLflow's
default ``./mlruns``: ``MLFLOW_TRACKING_URI`` if set, else ``sqlite:///<repo>/mlflow.db``) and tags
its runs with :func:`git_commit`. :func:`ensure_experiment` creates the database and an
experiment once, before parallel training processes write to the same SQLite file.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


def tracking_uri() -> str:
    """The MLflow tracking URI: ``MLFLOW_TRACKING_URI`` if set, else ``sqlite:///<repo>/mlflow.db``."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path('mlflow.db').resolve()}"


def git_commit() -> str:
    """HEAD commit of the working folder's repository, or ``'unknown'``."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def ensure_experiment(uri: str, name: str) -> str:
    """The id of experiment ``name`` at ``uri``, created (with the database) if missing."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    found = client.get_experiment_by_name(name)
    return found.experiment_id if found is not None else client.create_experiment(name)
