"""The shared ``nav_env`` params section: the low-level episode budget and the success distance.

Used by every stage that runs navigation episodes (``nav_reference``, ``nav_eval``), so both
score with the same VLN-CE settings (``../shared/reference/vln-ce-evaluation.md`` §1.2).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from pipeline.params import build, section


@dataclasses.dataclass(frozen=True)
class NavEnvConfig:
    """``max_steps``: low-level actions per episode, STOP included (VLN-CE 500);
    ``success_distance``: metres (VLN-CE 3.0, SUCCESS / ORACLE_SUCCESS / NDTW)."""

    max_steps: int = 500
    success_distance: float = 3.0

    def validate(self) -> None:
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.success_distance <= 0:
            raise ValueError(f"success_distance must be > 0 m, got {self.success_distance}")


def nav_env_config(params: dict[str, Any]) -> NavEnvConfig:
    """The validated ``nav_env`` section of ``params.yaml``."""
    return build(NavEnvConfig, section(params, "nav_env"), "nav_env")
