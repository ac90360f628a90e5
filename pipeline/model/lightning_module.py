"""LightningModule wrapping either predictor, its losses and validation metrics.

Losses (``TrainConfig.loss``), all against the peak-10 target heatmap ``t`` ``(B, 120, 12)``:

* ``'mse'``: DC-VLN's ``MSELoss(reduction='none')(logits, t).sum() / B / 120`` on raw logits.
* ``'ce'``: soft cross-entropy (= KL up to a constant) between the softmax over all 1440 cells
  and ``t / sum(t)``; matches the decoder, which softmaxes over the whole map.
* ``'masked_ce'``: as ``'ce'``, but unreachable cells (linear-reachability mask of ``mask_map``)
  are removed from the softmax and from the target (renormalised), i.e. trained exactly as decoded.
  Samples with no target mass left contribute 0.

Choice (default ``masked_ce``): measured on **synthetic** rooms only (no real waypoint table was
available; 1000 train / 400 val nodes, d_model 64, 12 epochs, best-epoch val/avg_score for seeds
0 / 1): mse 0.485 / 0.443, ce 0.480 / 0.514, masked_ce 0.537 / 0.500 (learning-free reference
0.297); %Open >= 0.998 for all, since decoding masks anyway. Cross-entropy beats DC-VLN's MSE on
average; ce vs masked_ce is within seed noise. Re-measure on the real tables.

Validation decodes the (masked) logits with :func:`pipeline.model.decoding.decode` and logs, pooled
over the whole validation set: ``val/avg_score`` (DC-VLN Avg. Score, 0..10), ``val/open``
(%Open, fraction of waypoints on open cells), ``val/num_waypoints`` (mean per node) and
``val/loss``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

import lightning as L
import numpy as np
import torch
from torch import nn

from pipeline.conventions import FAR_CONTEXT_CHANNELS
from pipeline.io import InputError
from pipeline.model.datamodule import DataConfig
from pipeline.model.decoding import DecodeConfig, decode, linear_reachability_mask, waypoint_scores
from pipeline.model.depth_baseline import DepthBaseline, DepthBaselineConfig
from pipeline.model.predictor import ObstaclePredictor, ObstaclePredictorConfig
from pipeline.params import build

LossKind = Literal["mse", "ce", "masked_ce"]
MASK_FILL = -1.0e4  # finite stand-in for -inf inside the loss (keeps gradients finite)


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


def waypoint_loss(
    kind: LossKind, logits: torch.Tensor, target: torch.Tensor, mask_map: torch.Tensor, include_first: bool = False
) -> torch.Tensor:
    """Scalar training loss of one batch (see the module docstring); ``mask_map`` all zeros = no mask."""
    b = logits.shape[0]
    if kind == "mse":
        return ((logits - target) ** 2).sum() / b / logits.shape[1]
    t = target.clamp_min(0.0)
    if kind == "masked_ce":
        reach: torch.Tensor = linear_reachability_mask(mask_map, include_first)  # type: ignore[assignment]
        logits = logits.masked_fill(~reach, MASK_FILL)
        t = t * reach
    t = t.reshape(b, -1)
    total = t.sum(dim=1, keepdim=True)
    p = t / total.clamp_min(1e-12)
    logp = torch.log_softmax(logits.reshape(b, -1), dim=1)
    return -(p * logp).sum() / b


class WaypointModule(L.LightningModule):
    """Trains a predictor; hyperparameters are the :class:`TrainConfig` as a plain dict."""

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__()
        self.save_hyperparameters({"config": config})
        self.cfg = config_from_dict(config)
        self.model = build_predictor(self.cfg)
        self._val_sums: dict[str, float] = {}
        self.history: list[dict[str, float]] = []

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        return self.model(x) if context is None else self.model(x, context)

    def _loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self(batch["input"], batch.get("context"))
        loss = waypoint_loss(self.cfg.loss, logits, batch["target"], batch["mask_map"], self.cfg.decode.include_first)
        return loss, logits

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        loss, _ = self._loss(batch)
        self.log("train/loss", loss, on_step=True, on_epoch=True, batch_size=batch["target"].shape[0])
        return loss

    def on_validation_epoch_start(self) -> None:
        self._val_sums = {"score_sum": 0.0, "samples": 0.0, "open": 0.0, "candidates": 0.0, "loss_sum": 0.0}

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        loss, logits = self._loss(batch)
        mask = None if self.cfg.data.mask_source == "none" else batch["mask_map"]
        wp = decode(logits, mask, self.cfg.decode)
        sums = waypoint_scores(wp, batch["target"].cpu().numpy(), batch["open_mask"].cpu().numpy())
        sums["loss_sum"] = float(loss) * batch["target"].shape[0]
        for k, v in sums.items():
            self._val_sums[k] += v

    def on_validation_epoch_end(self) -> None:
        keys = sorted(self._val_sums)
        local = torch.tensor([self._val_sums[k] for k in keys], dtype=torch.float64, device=self.device)
        total = self.trainer.strategy.reduce(local, reduce_op="sum") if self.trainer.world_size > 1 else local
        s = dict(zip(keys, total.cpu().tolist()))
        n = max(s["samples"], 1.0)
        metrics = {
            "val/avg_score": s["score_sum"] / n,
            "val/open": s["open"] / max(s["candidates"], 1.0),
            "val/num_waypoints": s["candidates"] / n,
            "val/loss": s["loss_sum"] / n,
        }
        for k, v in metrics.items():
            self.log(k, v, sync_dist=False)
        if not self.trainer.sanity_checking:
            self.history.append({"epoch": float(self.current_epoch), **metrics})

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.AdamW(self.model.parameters(), lr=self.cfg.lr, weight_decay=self.cfg.weight_decay)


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
