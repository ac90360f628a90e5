"""Export parity (.pt2 / .onnx, dynamic batch), the exported-model inference API and its errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from pipeline import conventions as cv
from pipeline.export import ExportConfig, export_model, load_checkpoint_module, random_maps
from pipeline.io import InputError
from pipeline.predict import WaypointPredictor, main as predict_main

CONFIG = ExportConfig(parity_batches=(1, 7), max_batch=512)


class FarBias(nn.Module):
    """Tiny stand-in: a 3x3 conv of the map plus a bias that prefers far cells."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.conv = nn.Conv2d(1, 1, 3, padding=1)
        self.register_buffer("bias", torch.arange(12, dtype=torch.float32).repeat(120, 1) * 2.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x.unsqueeze(1)).squeeze(1) + self.bias


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[nn.Module, dict]:
    out = tmp_path_factory.mktemp("export")
    model = FarBias().eval()
    return model, export_model(model, out, CONFIG)


def test_standin_export_parity(exported: tuple[nn.Module, dict]) -> None:
    _, metrics = exported
    par = metrics["parity"]
    assert par["ok"], par
    assert set(par["pt2"]) == {"random_b1", "random_b7"} and par["max_abs_diff_onnx"] < 1e-4
    assert Path(metrics["pt2_path"]).is_file() and Path(metrics["onnx_path"]).is_file()
    assert not list(Path(metrics["onnx_path"]).parent.glob("*.data"))  # single-file ONNX
    json.dumps(metrics)


@pytest.mark.parametrize("suffix", ["pt2", "onnx"])
def test_dynamic_batch_1_and_5(exported: tuple[nn.Module, dict], suffix: str) -> None:
    model, metrics = exported
    pred = WaypointPredictor(metrics[f"{suffix}_path"])
    for b in (1, 5):
        x = random_maps(b, seed=b)
        with torch.no_grad():
            ref = model(x).numpy()
        assert np.abs(pred.logits(x.numpy()) - ref).max() < 1e-4


def _real_checkpoint(path: Path) -> nn.Module:
    """A small real ObstaclePredictor saved as the model engineer's checkpoint layout."""
    import dataclasses

    lm = pytest.importorskip("pipeline.model.lightning_module")
    from pipeline.model.predictor import ObstaclePredictorConfig

    config = lm.TrainConfig(obstacle=ObstaclePredictorConfig(d_model=16, heads=2, ff=32, layers=2))
    model = lm.build_predictor(config).eval()
    state = {f"model.{k}": v for k, v in model.state_dict().items()}
    torch.save({"state_dict": state, "hyper_parameters": {"config": dataclasses.asdict(config)}}, path)
    return model


def test_real_predictor_export_cli(tmp_path: Path) -> None:
    from pipeline.export import main as export_main

    model = _real_checkpoint(tmp_path / "best.ckpt")
    rc = export_main(["--ckpt", str(tmp_path / "best.ckpt"), "--out", str(tmp_path / "export"),
                      "--metrics", str(tmp_path / "export.json")])
    metrics = json.loads((tmp_path / "export.json").read_text())
    assert rc == 0 and metrics["parity"]["ok"], metrics["parity"]
    assert metrics["num_parameters"] == sum(p.numel() for p in model.parameters())
    for suffix in ("onnx", "pt2"):
        pred = WaypointPredictor(tmp_path / "export" / f"predictor.{suffix}")
        x = random_maps(5, seed=11)
        with torch.no_grad():
            assert np.abs(pred.logits(x.numpy()) - model(x).numpy()).max() < 1e-4
    assert export_main(["--ckpt", str(tmp_path / "missing.ckpt"), "--out", str(tmp_path / "x")]) == 2


def _staircase_map() -> tuple[np.ndarray, np.ndarray]:
    """Obstacle map whose row r has its first obstacle at column 1 + r % 6 (rows % 4 == 3: none)."""
    om = np.zeros((120, 12), np.uint8)
    first = np.full(120, 12)
    for r in range(120):
        if r % 4 != 3:
            first[r] = 1 + r % 6
            om[r, first[r]:] = 1
    return om, first


@pytest.mark.parametrize("suffix", ["pt2", "onnx"])
def test_no_waypoint_beyond_first_obstacle(exported: tuple[nn.Module, dict], suffix: str) -> None:
    _, metrics = exported
    pred = WaypointPredictor(metrics[f"{suffix}_path"])
    om, first = _staircase_map()
    wps = pred.from_obstacle_map(om, heading=1.0, position=[2.0, 0.1, -1.0])
    assert 1 <= len(wps) <= 5
    for w in wps:
        assert w["col"] < first[w["row"]]
        assert w["angle_rad"] == pytest.approx(w["row"] * cv.ANGLE_BIN)
        assert w["distance_m"] == pytest.approx(0.25 * (w["col"] + 1))
        xz = cv.cell_to_world(np.array([2.0, -1.0]), 1.0, w["row"], w["col"])
        assert (w["x"], w["z"]) == pytest.approx(tuple(xz))
    # the far-preferring stand-in picks unobstructed rows at the far edge
    assert all(w["col"] == 11 for w in wps if first[w["row"]] == 12)
    batch = pred.from_obstacle_map(np.stack([om, np.ones_like(om)]), heading=[0.0, 0.5])
    assert len(batch) == 2 and batch[1] == []  # an all-obstacle map has no reachable cell


def test_from_depth_panorama_and_cli(exported: tuple[nn.Module, dict], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    _, metrics = exported
    pred = WaypointPredictor(metrics["onnx_path"])
    # a wall 1.2 m ahead in every view: floor below, then a vertical face
    h = w = 48
    k = cv.pinhole_intrinsics(w, h, 90.0)
    v = np.arange(h) + 0.5
    b = (v - k[1, 2]) / k[1, 1]
    floor = np.where(b > 0, 1.25 / np.maximum(b, 1e-6), np.inf)
    depth = np.broadcast_to(np.minimum(floor, 1.2)[None, :, None], (12, h, w)).astype(np.float32)
    om = pred.obstacle_map_from_depth(depth, 1.25, 90.0)
    assert om.shape == (120, 12) and om.any()
    first = np.where(om.any(axis=1), om.argmax(axis=1), 12)
    wps = pred.from_depth_panorama(depth, 1.25, 90.0)
    assert wps and all(wp["col"] < first[wp["row"]] for wp in wps)

    np.save(tmp_path / "map.npy", _staircase_map()[0])
    assert predict_main(["--model", metrics["pt2_path"], "--obstacle-map", str(tmp_path / "map.npy")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"row", "col", "angle_rad", "distance_m", "x", "z", "score"} <= set(out["waypoints"][0])
    np.savez(tmp_path / "pano.npz", depth=depth, camera_height=1.25, hfov=90.0)
    assert predict_main(["--model", metrics["onnx_path"], "--depth", str(tmp_path / "pano.npz")]) == 0
    assert json.loads(capsys.readouterr().out)["waypoints"] == wps
    assert predict_main(["--model", str(tmp_path / "nope.onnx"), "--obstacle-map", str(tmp_path / "map.npy")]) == 2


def test_model_file_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        WaypointPredictor(tmp_path / "missing.onnx")
    for name in ("bad.onnx", "bad.pt2"):
        (tmp_path / name).write_bytes(b"garbage")
        with pytest.raises(InputError, match=name):
            WaypointPredictor(tmp_path / name)
    (tmp_path / "m.ckpt").write_bytes(b"x")
    with pytest.raises(InputError, match="expected a .onnx or .pt2"):
        WaypointPredictor(tmp_path / "m.ckpt")


def test_checkpoint_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="checkpoint not found"):
        load_checkpoint_module(tmp_path / "missing.ckpt", loader=lambda p: FarBias())
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(b"\x00not a checkpoint")
    with pytest.raises(InputError, match="corrupt.ckpt"):
        load_checkpoint_module(corrupt, loader=lambda p: torch.load(p, weights_only=True))
    with pytest.raises(InputError, match="expected an nn.Module"):
        load_checkpoint_module(corrupt, loader=lambda p: {"state_dict": {}})
    try:
        import pipeline.model.lightning_module  # noqa: F401
    except ImportError:
        return
    with pytest.raises(InputError, match="corrupt.ckpt"):
        load_checkpoint_module(corrupt)  # the model's own load_predictor


def test_bad_obstacle_map_shape(exported: tuple[nn.Module, dict]) -> None:
    pred = WaypointPredictor(exported[1]["onnx_path"])
    with pytest.raises(InputError, match="120, 12"):
        pred.from_obstacle_map(np.zeros((12, 120)))
    assert not math.isnan(pred.logits(np.zeros((120, 12))).sum())
