"""Data stages that run scenes in parallel processes give the same outputs as the serial run:
``graphs.workers`` (per-scene seeds), ``obstacle_maps.workers`` and ``waypoints.workers``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]


def _write_params(root: Path, params: dict, section: str, workers: int) -> None:
    params = {**params, section: {**params[section], "workers": workers}}
    (root / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))


def _graphs_text(root: Path) -> str:
    return "\n".join((root / "data/graphs" / f"{s}.json").read_text() for s in ("train", "val_unseen"))


def _obstacle_arrays(root: Path) -> dict[str, np.ndarray]:
    out = {}
    for f in sorted((root / "data/obstacle_maps").glob("*.npz")):
        with np.load(f) as data:
            out.update({f"{f.stem}/{k}": data[k] for k in data.files})
    return out


@pytest.fixture
def workspace(tmp_path: Path, shared_data: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, dict]:
    from pipeline.stages import navigability, scenes

    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["scenes"].update({"count": 3, "splits": {"train": 0.67, "val_unseen": 0.33},
                             "procedural": {"area_range": [40.0, 60.0], "rooms_range": [3, 4], "max_levels": 1,
                                            "clutter_density": 0.5}})
    params["embodiment"]["presets"]["r2r_ce"].update({"depth_width": 64, "depth_height": 64})
    params["graphs"].update({"figures": True, "reference_dcvln_dir": str(shared_data / "dcvln_graphs")})
    params["render"].update({"workers": 1, "rgb_nodes": "none", "max_nodes_per_scene": 4})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("OWP_NO_PROGRESS", "1")
    scenes.main()
    navigability.main()
    return tmp_path, params


def test_parallel_data_stages_equal_serial(workspace: tuple[Path, dict]) -> None:
    from pipeline.stages import graphs, obstacle_maps, render, waypoints

    root, params = workspace
    _write_params(root, params, "graphs", 1)
    graphs.main()
    serial_graphs = _graphs_text(root)
    figures = sorted(p.name for p in (root / "reports/figures/topdown").glob("*.png"))
    _write_params(root, params, "graphs", 2)
    graphs.main()
    assert _graphs_text(root) == serial_graphs
    assert len(figures) == 3 and sorted(p.name for p in (root / "reports/figures/topdown").glob("*.png")) == figures

    render.main()
    _write_params(root, params, "obstacle_maps", 1)
    obstacle_maps.main()
    serial_maps = _obstacle_arrays(root)
    _write_params(root, params, "obstacle_maps", 2)
    obstacle_maps.main()
    parallel_maps = _obstacle_arrays(root)
    assert serial_maps.keys() == parallel_maps.keys() and len(serial_maps) == 3 * 3
    for key, value in serial_maps.items():
        np.testing.assert_array_equal(parallel_maps[key], value, err_msg=key)

    tables = {}
    for workers in (1, 2):
        _write_params(root, params, "waypoints", workers)
        waypoints.main()
        tables[workers] = {p.name: p.read_bytes() for p in sorted((root / "data/waypoints").glob("*.parquet"))}
        tables[workers]["quality"] = (root / "reports/obstacle_maps_detail.json").read_bytes()
    assert tables[2] == tables[1] and len(tables[1]) == 3


@pytest.mark.parametrize("section", ["graphs", "obstacle_maps", "waypoints"])
def test_workers_must_be_positive(workspace: tuple[Path, dict], section: str) -> None:
    import importlib

    root, params = workspace
    _write_params(root, params, section, 0)
    with pytest.raises(ValueError, match="workers"):
        importlib.import_module(f"pipeline.stages.{section}").main()
