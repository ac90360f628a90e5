"""The graphs stage gives the same graphs with ``graphs.workers`` 1 and 2 (per-scene seeds)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]


def _run_graphs(root: Path, params: dict, workers: int) -> str:
    from pipeline.stages import graphs

    params = {**params, "graphs": {**params["graphs"], "workers": workers}}
    (root / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    graphs.main()
    return "\n".join((root / "data/graphs" / f"{s}.json").read_text() for s in ("train", "val_unseen"))


def test_parallel_graphs_equal_serial(tmp_path: Path, shared_data: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pipeline.stages import navigability, scenes

    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["scenes"].update({"count": 3, "splits": {"train": 0.67, "val_unseen": 0.33},
                             "procedural": {"area_range": [40.0, 60.0], "rooms_range": [3, 4], "max_levels": 1,
                                            "clutter_density": 0.5}})
    params["graphs"].update({"figures": True, "reference_dcvln_dir": str(shared_data / "dcvln_graphs")})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("OWP_NO_PROGRESS", "1")
    scenes.main()
    navigability.main()
    serial = _run_graphs(tmp_path, params, 1)
    figures = sorted(p.name for p in (tmp_path / "reports/figures/topdown").glob("*.png"))
    parallel = _run_graphs(tmp_path, params, 2)
    assert parallel == serial
    assert len(figures) == 3
    assert sorted(p.name for p in (tmp_path / "reports/figures/topdown").glob("*.png")) == figures
    with pytest.raises(Exception, match="workers"):
        _run_graphs(tmp_path, params, 0)
