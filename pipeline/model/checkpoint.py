"""What a trained predictor is, without Lightning: the training config and the checkpoint format.

:class:`TrainConfig` (everything a training run needs), :func:`build_predictor` (the network a
config selects) and the checkpoint files the ``train`` stage writes (Lightning's format: plain-type
``hyper_parameters.config`` + ``state_dict`` with ``model.`` keys), read with ``weights_only``.
Evaluation, export and the navigator load models through here, so they never import Lightning
(about 5 s per process on this machine); :mod:`pipeline.model.lightning_module` trains them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from pipeline.conventions import FAR_CONTEXT_CHANNELS
from pipeline.io import InputError
from pipeline.model.datamodule import DataConfig
from pipeline.model.decoding import DecodeConfig
from pipeline.model.depth_baseline import DepthBaseline, DepthBaselineConfig
from pipeline.model.predictor import ObstaclePredictor, ObstaclePredictorConfig
from pipeline.params import build

LossKind = Literal["mse", "ce", "masked_ce"]


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; ``model`` picks ``obstacle`` (paper) or ``depth`` (baseline)."""

    name: str = "obstacle_gradient"
    model: Literal["obstacle", "depth"] = "obstacle"
    loss: LossKind = "masked_ce"
    lr: float = 1.0e-4
    weight_decay: float = 0.01
    epochs: int = 30
    seed: int = 0
    accelerator: str = "cpu"
    devices: int | str = 1
    strategy: str = "auto"
    precision: str = "32-true"
    deterministic: bool = True
    enable_progress_bar: bool = False
    log_every_n_steps: int = 10
    monitor: str = "val/avg_score"
    monitor_mode: Literal["max", "min"] = "max"
    experiment: str = "waypoint_predictor"
    csv_dir: str = "reports/training"
    obstacle: ObstaclePredictorConfig = dataclasses.field(default_factory=ObstaclePredictorConfig)
    depth: DepthBaselineConfig = dataclasses.field(default_factory=DepthBaselineConfig)
    data: DataConfig = dataclasses.field(default_factory=DataConfig)
    decode: DecodeConfig = dataclasses.field(default_factory=DecodeConfig)

    def validate(self) -> None:
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError("need lr > 0 and weight_decay >= 0")
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if (self.model == "depth") != (self.data.input == "depth"):
            raise ValueError(f"model '{self.model}' does not match data.input '{self.data.input}'")
        want = FAR_CONTEXT_CHANNELS if self.data.context == "far" else 0
        if self.model == "obstacle" and self.obstacle.context_channels != want:
            raise ValueError(f"data.context '{self.data.context}' needs obstacle.context_channels {want}, "
                             f"got {self.obstacle.context_channels}")
        if self.log_every_n_steps < 1:
            raise ValueError("log_every_n_steps must be >= 1")


def config_from_dict(values: dict[str, Any], source: str = "checkpoint") -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from :func:`dataclasses.asdict` output (validated)."""
    return build(TrainConfig, values, "train", source)


def build_predictor(config: TrainConfig) -> nn.Module:
    """The network selected by ``config.model``."""
    if config.model == "depth":
        return DepthBaseline(config.depth)
    return ObstaclePredictor(config.obstacle)


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """Plain-type dict of a config (tuples become lists, so checkpoints load with weights_only)."""

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, np.generic):
            return v.item()
        return v

    return plain(dataclasses.asdict(config))


def load_checkpoint(ckpt_path: str | Path) -> dict[str, Any]:
    """Read a Lightning checkpoint (plain types only); missing or corrupt -> :class:`InputError`."""
    p = Path(ckpt_path)
    if not p.is_file():
        raise InputError(f"checkpoint not found: {p}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for truncated/garbage pickles
        raise InputError(f"checkpoint {p} is corrupt or not a torch checkpoint: {exc}") from exc
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "config" not in ckpt.get("hyper_parameters", {}):
        raise InputError(f"checkpoint {p}: expected 'state_dict' and 'hyper_parameters.config' (a WaypointModule one)")
    return ckpt


def load_predictor(ckpt_path: str | Path) -> nn.Module:
    """The trained network (eval mode, CPU) from a checkpoint; problems raise :class:`InputError`."""
    ckpt = load_checkpoint(ckpt_path)
    try:
        config = config_from_dict(ckpt["hyper_parameters"]["config"], source=str(ckpt_path))
    except ValueError as exc:
        raise InputError(f"checkpoint {ckpt_path}: bad config: {exc}") from exc
    model = build_predictor(config)
    state = {k[len("model."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise InputError(f"checkpoint {ckpt_path}: weights do not match the model: {exc}") from exc
    return model.eval()
