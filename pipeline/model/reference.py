"""A learning-free reference predictor: the floor any trained predictor must beat.

For each angle row, ``reach`` = number of linearly reachable cells (before the first obstacle).
A clearance-aware reach ``c[r]`` is the circular minimum of ``reach`` over rows ``r +- clearance_rows``
(a waypoint should be reachable with some lateral room). Rows with ``c[r] >= min_cols`` are free;
maximal circular runs of free rows are the free angular sectors. Sectors wider than
``max_sector_rows`` are cut into equal parts. Each part proposes one cell: its row with the largest
``c`` (ties: nearest the part's centre), at column ``c - 1 - margin_cols`` (the farthest open cell,
pulled back by a margin). Proposals get logits ``c`` (plus a small tie-break), all other cells
``-inf``, and go through the same NMS as the learned models (:func:`pipeline.model.decoding.decode`),
which enforces angular spacing and the top-K limit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import nn

from pipeline.conventions import NUM_ANGLES, NUM_DISTANCES
from pipeline.model.decoding import linear_reachability_mask


@dataclasses.dataclass(frozen=True)
class ReferenceConfig:
    """Settings of :func:`reference_logits`."""

    clearance_rows: int = 2
    min_cols: int = 3
    max_sector_rows: int = 30
    margin_cols: int = 1

    def validate(self) -> None:
        if self.clearance_rows < 0 or self.margin_cols < 0:
            raise ValueError("clearance_rows and margin_cols must be >= 0")
        if not 1 <= self.min_cols <= NUM_DISTANCES:
            raise ValueError(f"min_cols must be in [1, {NUM_DISTANCES}], got {self.min_cols}")
        if self.max_sector_rows < 1:
            raise ValueError(f"max_sector_rows must be >= 1, got {self.max_sector_rows}")


def clearance_reach(obstacle_map: np.ndarray, clearance_rows: int) -> np.ndarray:
    """Per-row circular min over ``+-clearance_rows`` of the reachable cell count ``(120,)``."""
    reach = linear_reachability_mask(obstacle_map).sum(axis=-1)
    shifted = [np.roll(reach, s) for s in range(-clearance_rows, clearance_rows + 1)]
    return np.min(np.stack(shifted), axis=0)


def free_sectors(free: np.ndarray) -> list[np.ndarray]:
    """Maximal circular runs of True in a ``(120,)`` boolean row vector, as row-index arrays."""
    n = free.shape[0]
    if free.all():
        return [np.arange(n)]
    if not free.any():
        return []
    start = int(np.flatnonzero(~free)[0])  # begin scanning right after a blocked row
    order = (start + 1 + np.arange(n)) % n
    runs: list[list[int]] = []
    current: list[int] = []
    for r in order:
        if free[r]:
            current.append(int(r))
        elif current:
            runs.append(current)
            current = []
    if current:
        runs.append(current)
    return [np.asarray(r) for r in runs]


def reference_logits(obstacle_map: np.ndarray, config: ReferenceConfig = ReferenceConfig()) -> np.ndarray:
    """Proposal logits ``(120, 12)`` for one obstacle map (``-inf`` except at proposals)."""
    c = clearance_reach(np.asarray(obstacle_map), config.clearance_rows)
    out = np.full((NUM_ANGLES, NUM_DISTANCES), -np.inf, dtype=np.float32)
    for sector in free_sectors(c >= config.min_cols):
        n_parts = int(np.ceil(len(sector) / config.max_sector_rows))
        for part in np.array_split(sector, n_parts):
            centre = (len(part) - 1) / 2.0
            tie = -np.abs(np.arange(len(part)) - centre) / (10.0 * len(part))
            j = int(np.argmax(c[part] + tie))
            row = int(part[j])
            col = max(int(c[row]) - 1 - config.margin_cols, 0)
            out[row, col] = max(out[row, col], float(c[row] + tie[j]))
    return out


class ReferencePredictor(nn.Module):
    """Learning-free predictor: obstacle map ``(B, 120, 12)`` -> proposal logits ``(B, 120, 12)``."""

    def __init__(self, config: ReferenceConfig = ReferenceConfig()) -> None:
        super().__init__()
        config.validate()
        self.config = config

    def forward(self, obstacle: torch.Tensor) -> torch.Tensor:
        """Batched :func:`reference_logits`."""
        maps = obstacle.detach().cpu().numpy()
        out = np.stack([reference_logits(m, self.config) for m in maps])
        return torch.from_numpy(out).to(obstacle.device)
