"""Export the best predictor checkpoint to ``torch.export`` (.pt2) and ONNX, with parity checks.

Both artifacts take ``obstacle_map`` float32 ``(B, 120, 12)`` (1 = obstacle, grid of
:mod:`pipeline.conventions`) and return ``logits`` float32 ``(B, 120, 12)``; the batch dimension
is dynamic (``torch.export.Dim("batch")``, ONNX dim name ``batch``). Parity = max abs difference
eager vs exported program and eager vs onnxruntime on random binary maps (and optionally real
maps) at each ``ExportConfig.parity_batches`` size.

CLI::

    python -m pipeline.export --ckpt models/<predictor>/best.ckpt --out models/export \
        --metrics reports/export.json [--waypoints data/waypoints/val_unseen.parquet]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch
from torch import nn

from pipeline.conventions import NUM_ANGLES, NUM_DISTANCES
from pipeline.io import InputError, atomic_path, write_json

INPUT_NAME = "obstacle_map"
OUTPUT_NAME = "logits"


@dataclasses.dataclass(frozen=True)
class ExportConfig:
    """Export settings."""

    example_batch: int = 2  # trace batch; must be >= 2 (batch 1 would be specialised)
    max_batch: int = 4096  # upper bound of the dynamic batch dimension
    parity_batches: tuple[int, ...] = (1, 7)
    obstacle_fraction: float = 0.3  # density of the random binary parity maps
    opset: int | None = None  # None: the exporter's default
    seed: int = 0
    atol: float = 1e-4  # parity passes when every max abs diff is <= atol

    def validate(self) -> None:
        if self.example_batch < 2:
            raise ValueError(f"example_batch must be >= 2, got {self.example_batch}")
        if self.max_batch < max(self.parity_batches + (self.example_batch,)):
            raise ValueError("max_batch must cover example_batch and every parity batch")
        if min(self.parity_batches, default=1) < 1:
            raise ValueError("parity_batches must be >= 1")


def load_checkpoint_module(
    ckpt: str | os.PathLike[str], loader: Callable[[str], nn.Module] | None = None
) -> nn.Module:
    """Predictor ``nn.Module`` from a checkpoint via ``loader`` (default: the model's
    ``load_predictor``); a missing or unreadable checkpoint raises :class:`InputError`."""
    p = Path(ckpt)
    if not p.is_file():
        raise InputError(f"checkpoint not found: {p}")
    if loader is None:
        from pipeline.model.lightning_module import load_predictor as loader  # noqa: PLC0415
    try:
        module = loader(str(p))
    except InputError:
        raise
    except Exception as exc:  # corrupt pickle / zip, wrong keys, ...
        raise InputError(f"checkpoint {p} could not be loaded: {type(exc).__name__}: {exc}") from exc
    if not isinstance(module, nn.Module):
        raise InputError(f"checkpoint {p}: loader returned {type(module).__name__}, expected an nn.Module")
    return module.eval()


def random_maps(batch: int, fraction: float = 0.3, seed: int = 0) -> torch.Tensor:
    """Random binary obstacle maps ``(batch, 120, 12)`` float32."""
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(batch, NUM_ANGLES, NUM_DISTANCES, generator=g) < fraction).float()


def _batch_dim(config: ExportConfig) -> Any:
    return torch.export.Dim("batch", min=1, max=config.max_batch)


def export_program(model: nn.Module, config: ExportConfig = ExportConfig()) -> torch.export.ExportedProgram:
    """``torch.export`` program of ``model`` (eval mode) with a dynamic batch dimension."""
    example = random_maps(config.example_batch, config.obstacle_fraction, config.seed)
    with torch.no_grad():
        return torch.export.export(model.eval(), (example,), dynamic_shapes=({0: _batch_dim(config)},))


@contextlib.contextmanager
def _atomic_with_suffix(path: str | os.PathLike[str]) -> Iterator[str]:
    """Like :func:`pipeline.io.atomic_path`, but the temporary name keeps ``path``'s suffix."""
    with atomic_path(path) as tmp:
        named = str(tmp) + Path(path).suffix
        try:
            yield named
            os.replace(named, tmp)
        finally:
            if os.path.exists(named):
                os.unlink(named)


def save_pt2(model: nn.Module, path: str | os.PathLike[str], config: ExportConfig = ExportConfig()) -> Path:
    """Export and save the program as ``.pt2`` atomically."""
    program = export_program(model, config)
    with _atomic_with_suffix(path) as tmp:
        torch.export.save(program, tmp)
    return Path(path)


def save_onnx(model: nn.Module, path: str | os.PathLike[str], config: ExportConfig = ExportConfig()) -> Path:
    """Export to a single-file ONNX (dynamo exporter, dynamic batch) atomically."""
    example = random_maps(config.example_batch, config.obstacle_fraction, config.seed)
    with _atomic_with_suffix(path) as onnx_path:
        torch.onnx.export(
            model.eval(), (example,), onnx_path, dynamo=True, external_data=False,
            dynamic_shapes=({0: _batch_dim(config)},), input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
            opset_version=config.opset, verbose=False,
        )
    return Path(path)


def _max_abs(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape != b.shape:
        raise RuntimeError(f"parity: output shape {a.shape} differs from eager {b.shape}")
    return float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64))))


def parity(
    model: nn.Module,
    pt2_path: str | os.PathLike[str],
    onnx_path: str | os.PathLike[str],
    config: ExportConfig = ExportConfig(),
    real_maps: np.ndarray | None = None,
) -> dict[str, Any]:
    """Max abs diff eager vs .pt2 and eager vs onnxruntime per batch size (and on real maps)."""
    import onnxruntime as ort  # noqa: PLC0415

    program = torch.export.load(str(pt2_path)).module()
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    inputs = {f"random_b{b}": random_maps(b, config.obstacle_fraction, config.seed + b) for b in config.parity_batches}
    if real_maps is not None and len(real_maps):
        for b in config.parity_batches:
            inputs[f"real_b{b}"] = torch.as_tensor(np.asarray(real_maps[:b], np.float32))
    out: dict[str, Any] = {"pt2": {}, "onnx": {}}
    model = model.eval()
    with torch.no_grad():
        for name, x in inputs.items():
            ref = model(x).numpy()
            out["pt2"][name] = _max_abs(program(x).numpy(), ref)
            out["onnx"][name] = _max_abs(session.run([OUTPUT_NAME], {INPUT_NAME: x.numpy()})[0], ref)
    out["max_abs_diff_pt2"] = max(out["pt2"].values())
    out["max_abs_diff_onnx"] = max(out["onnx"].values())
    out["atol"] = config.atol
    out["ok"] = bool(out["max_abs_diff_pt2"] <= config.atol and out["max_abs_diff_onnx"] <= config.atol)
    return out


def export_model(
    model: nn.Module,
    out_dir: str | os.PathLike[str],
    config: ExportConfig = ExportConfig(),
    stem: str = "predictor",
    real_maps: np.ndarray | None = None,
) -> dict[str, Any]:
    """Write ``<out_dir>/<stem>.pt2`` and ``.onnx``; return paths, sizes, timings and parity."""
    config.validate()
    out = Path(out_dir)
    t0 = time.perf_counter()
    pt2 = save_pt2(model, out / f"{stem}.pt2", config)
    t1 = time.perf_counter()
    onnx_file = save_onnx(model, out / f"{stem}.onnx", config)
    t2 = time.perf_counter()
    return {
        "pt2_path": str(pt2),
        "onnx_path": str(onnx_file),
        "pt2_bytes": pt2.stat().st_size,
        "onnx_bytes": onnx_file.stat().st_size,
        "num_parameters": int(sum(p.numel() for p in model.parameters())),
        "export_seconds": {"pt2": round(t1 - t0, 3), "onnx": round(t2 - t1, 3)},
        "dynamic_batch": {"min": 1, "max": config.max_batch},
        "parity": parity(model, pt2, onnx_file, config, real_maps),
    }


def _real_maps(waypoints: str | None, n: int) -> np.ndarray | None:
    if not waypoints:
        return None
    from pipeline.waypoint_table import load_waypoint_arrays  # noqa: PLC0415

    return np.asarray(load_waypoint_arrays(waypoints)["obstacle_gradient"][:n], np.float32)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; prints the metrics JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="Lightning checkpoint (models/<predictor>/best.ckpt)")
    ap.add_argument("--out", default="models/export", help="output folder for predictor.pt2 / .onnx")
    ap.add_argument("--metrics", default="reports/export.json", help="parity metrics JSON")
    ap.add_argument("--waypoints", default=None, help="waypoint table for real-map parity inputs")
    ap.add_argument("--stem", default="predictor")
    args = ap.parse_args(argv)
    config = ExportConfig()
    try:
        model = load_checkpoint_module(args.ckpt)
        metrics = export_model(model, args.out, config, args.stem, _real_maps(args.waypoints, max(config.parity_batches)))
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    metrics["checkpoint"] = args.ckpt
    write_json(args.metrics, metrics)
    print(json.dumps(metrics, indent=2))
    return 0 if metrics["parity"]["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
