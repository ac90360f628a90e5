"""End to end: `dvc repro` on tiny params in a temporary git+DVC repo, then a no-op repro."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

TINY = {
    "scenes": {"count": 3, "splits": {"train": 0.67, "val_unseen": 0.33},
               "procedural": {"area_range": [40.0, 60.0], "rooms_range": [3, 4], "clutter_density": 0.5}},
    "render": {"workers": 1},
    "waypoints": {"figure_nodes": 1},
    "evaluate": {"figure_nodes": 1},
    "export": {"parity_nodes": 8},
    # the held-out set: the shared test room (no ceiling), a few nodes
    "holdout": {"pattern": "simple_room.glb", "max_nodes": 8, "navigability": {"require_ceiling": False}},
}


def _merge(base: dict, over: dict) -> dict:
    for k, v in over.items():
        base[k] = _merge(base.get(k, {}), v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return base


def _run(cmd: list[str], cwd: Path, env: dict) -> str:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-6000:]}"
    return proc.stdout + proc.stderr


def make_repo(root: Path, shared_data: Path, overrides: dict) -> tuple[Path, dict]:
    """A temporary git+DVC repo holding the project's tracked files and tiny params."""
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        src = REPO / f
        if src.is_file():
            (root / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, root / f)
    params = yaml.safe_load((root / "params.yaml").read_text())
    _merge(params, TINY)
    _merge(params, overrides)
    body = params["embodiment"]["presets"]["r2r_ce"]
    body.update({"depth_width": 64, "depth_height": 64, "rgb_width": 32, "rgb_height": 32})
    params["train"]["common"].update({"epochs": 2, "log_every_n_steps": 1})
    params["train"]["common"]["obstacle"].update({"d_model": 16, "ff": 32, "heads": 2})
    params["train"]["common"]["depth"].update({"d_model": 16, "ff": 32, "heads": 2, "depth_size": 32})
    params["train"]["common"]["data"].update({"depth_size": 32})
    params["graphs"]["reference_dcvln_dir"] = str(shared_data / "dcvln_graphs")
    params["holdout"]["dir"] = str(shared_data / "meshes")
    (root / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    env = {**os.environ, "OWP_NO_PROGRESS": "1", "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "MLFLOW_TRACKING_URI": f"sqlite:///{root / 'mlflow.db'}", "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    _run(["git", "init", "-q"], root, env)
    _run(["git", "add", "-A"], root, env)
    _run(["git", "commit", "-qm", "tiny"], root, env)
    return root, env


@pytest.fixture(scope="module")
def tiny_repo(tmp_path_factory, shared_data) -> tuple[Path, dict]:
    root, env = make_repo(tmp_path_factory.mktemp("e2e") / "repo", shared_data, {})
    out = _run(["dvc", "repro"], root, env)
    return root, {"env": env, "first": out}


def test_repro_produces_every_output(tiny_repo):
    root, _ = tiny_repo
    index = json.loads((root / "data/scenes/scenes.json").read_text())
    assert len(index["scenes"]) == 3
    assert {s["split"] for s in index["scenes"]} == {"train", "val_unseen"}
    for split in ("train", "val_unseen"):
        graphs = json.loads((root / f"data/graphs/{split}.json").read_text())
        assert graphs and all(g["nodes"] and g["edges"] for g in graphs.values())
        assert (root / f"data/waypoints/{split}.parquet").is_file()
    assert len(list((root / "data/panoramas").glob("*.arrow"))) == 3
    assert len(list((root / "reports/figures/topdown").glob("*.png"))) == 3
    quality = json.loads((root / "reports/obstacle_maps.json").read_text())
    assert set(quality["agreement"]) == {"gradient", "height"}
    metrics = json.loads((root / "reports/waypoint_metrics.json").read_text())
    assert {"ours_gradient", "ours_no_mask", "ours_fixed_height", "depth_baseline", "reference"} <= set(metrics)
    for m in metrics.values():
        assert 0.0 <= m["pct_open"] <= 100.0 and 0.0 <= m["avg_score"] <= 10.0
    assert "%Open" in (root / "reports/waypoint_table.md").read_text()
    export = json.loads((root / "reports/export.json").read_text())
    assert (root / "models/export/predictor.onnx").is_file() and (root / "models/export/predictor.pt2").is_file()
    assert export["parity"]
    for variant in ("obstacle_gradient", "obstacle_height", "depth"):
        assert (root / f"models/{variant}/best.ckpt").is_file()
        assert (root / f"reports/training/{variant}/metrics.csv").is_file()
    assert (root / "data/predictions/val_unseen.parquet").is_file()


def test_repro_produces_the_holdout_table(tiny_repo):
    """The held-out real mesh goes through the data stages and every predictor is scored on it."""
    root, _ = tiny_repo
    from pipeline.waypoint_table import load_waypoint_arrays

    arrays = load_waypoint_arrays(root / "data/holdout/data/waypoints/holdout.parquet")
    assert 0 < len(arrays["scene_id"]) <= 8 and set(arrays["scene_id"]) == {"simple_room"}
    metrics = json.loads((root / "reports/waypoint_metrics_holdout.json").read_text())
    assert {"ours_gradient", "depth_baseline", "reference"} <= set(metrics)
    assert "holdout (real meshes" in (root / "reports/waypoint_table_holdout.md").read_text()


def test_mlflow_runs_logged(tiny_repo):
    root, ctx = tiny_repo
    code = ("import mlflow; mlflow.set_tracking_uri('" + ctx["env"]["MLFLOW_TRACKING_URI"] + "'); "
            "df = mlflow.search_runs(experiment_names=['waypoint_predictor']); print(len(df)); "
            "print(sorted(df['tags.stage'].dropna().unique().tolist()) if 'tags.stage' in df else [])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True).stdout
    lines = out.strip().splitlines()
    assert int(lines[0]) >= 5  # three trainings, evaluate, export
    assert {"train", "evaluate", "export"} <= set(eval(lines[1]))


def test_second_repro_is_a_noop(tiny_repo):
    root, ctx = tiny_repo
    out = _run(["dvc", "repro"], root, ctx["env"])
    assert "Data and pipelines are up to date" in out, out[-3000:]


def test_dvc_experiment_gives_comparable_mlflow_runs(tiny_repo):
    root, ctx = tiny_repo
    _run(["dvc", "exp", "run", "-S", "train.common.lr=0.0003"], root, ctx["env"])
    show = json.loads(subprocess.run(["dvc", "exp", "show", "--json"], cwd=root, env=ctx["env"],
                                     capture_output=True, text=True, check=True).stdout)
    assert show, "dvc exp show returned nothing"
    code = ("import mlflow, json; mlflow.set_tracking_uri('" + ctx["env"]["MLFLOW_TRACKING_URI"] + "'); "
            "df = mlflow.search_runs(experiment_names=['waypoint_predictor'], "
            "filter_string=\"tags.predictor = 'obstacle_gradient'\"); "
            "print(json.dumps({'lr': df['params.config/lr'].tolist(), 'exp': df['tags.dvc_exp_name'].tolist(), "
            "'score': df['metrics.val/avg_score'].tolist()}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True).stdout
    runs = json.loads(out.strip().splitlines()[-1])
    assert sorted(float(v) for v in runs["lr"]) == [0.0001, 0.0003]
    assert any(runs["exp"]) and all(s == s for s in runs["score"])  # the experiment run is tagged, both scored
