"""Stage ``evaluate``: every predictor on val_unseen with DC-VLN's waypoint metrics.

Rows (the paper's Table III layout): our predictor on the gradient map with the
linear-reachability mask; the same without the mask; our model trained and masked on the
fixed-height map; the DC-VLN/ETPNav-style depth-input baseline (no mask, as in DC-VLN); the
learning-free reference. Writes reports/waypoint_metrics.json (DVC metrics),
reports/waypoint_table.md, data/predictions/val_unseen.parquet and figures; logs one MLflow run.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import torch

from pipeline.io import write_json, write_text
from pipeline.metrics.waypoint import format_table_markdown, waypoint_metrics
from pipeline.model.decoding import DecodeConfig
from pipeline.model.datamodule import DataConfig, WaypointDataset
from pipeline.model.lightning_module import load_predictor
from pipeline.model.reference import reference_logits
from pipeline.params import build, section
from pipeline.predictions import predictions_from_logits, write_predictions
from pipeline.stages.common import derived_seed, global_seed, print_summary, stage_params
from pipeline.stages.train import tracking_uri, variant_config
from pipeline.waypoint_table import load_waypoint_arrays

SPLIT = "val_unseen"
METRICS_PATH = Path("reports/waypoint_metrics.json")
TABLE_PATH = Path("reports/waypoint_table.md")
PREDICTIONS_PATH = Path(f"data/predictions/{SPLIT}.parquet")
FIGURES_DIR = Path("reports/figures/predictions")


@dataclasses.dataclass(frozen=True)
class EvaluateStage:
    decode: DecodeConfig = DecodeConfig()
    figure_nodes: int = 6
    batch_size: int = 64


# row key -> (label, trained variant or None, reachability-mask map key or None)
ROWS = {
    "ours_gradient": ("Ours: obstacle map (gradient) + mask", "obstacle_gradient", "obstacle_gradient"),
    "ours_no_mask": ("Ours w/o reachability mask", "obstacle_gradient", None),
    "ours_fixed_height": ("Ours on fixed-height map + mask", "obstacle_height", "obstacle_height"),
    "depth_baseline": ("Depth input (DC-VLN/ETPNav style)", "depth", None),
    "reference": ("Learning-free reference (free sectors)", None, "obstacle_gradient"),
}


@torch.no_grad()
def predict_logits(model: torch.nn.Module, dataset: WaypointDataset, batch_size: int) -> np.ndarray:
    """(N, 120, 12) logits of a model over a dataset, in dataset order."""
    model.eval()
    out = []
    for start in range(0, len(dataset), batch_size):
        xs = torch.stack([dataset[i]["input"] for i in range(start, min(start + batch_size, len(dataset)))])
        out.append(model(xs).float().numpy())
    return np.concatenate(out) if out else np.zeros((0, 120, 12), np.float32)


def main() -> None:
    params = stage_params()
    stage = build(EvaluateStage, section(params, "evaluate"), "evaluate")
    arrays = load_waypoint_arrays(f"data/waypoints/{SPLIT}.parquet")
    logits_cache: dict[str, np.ndarray] = {}
    metrics: dict[str, dict] = {}
    records = []
    cells_by_row: dict[str, list] = {}
    for key, (label, variant, mask_key) in ROWS.items():
        if variant is None:
            logits = np.stack([reference_logits(m) for m in arrays["obstacle_gradient"]]) if len(arrays["scene_id"]) else np.zeros((0, 120, 12))
        else:
            if variant not in logits_cache:
                cfg = variant_config(params, variant)
                model = load_predictor(Path("models") / variant / "best.ckpt")
                logits_cache[variant] = predict_logits(model, WaypointDataset(arrays, cfg.data), stage.batch_size)
            logits = logits_cache[variant]
        preds = predictions_from_logits(key, arrays, logits, mask_key, stage.decode)
        records.extend(preds)
        cells = [p.cells for p in preds]
        cells_by_row[label] = cells
        metrics[key] = {"label": label, **waypoint_metrics(cells, arrays)}
        metrics[key]["dcvln_mirror"] = {k: waypoint_metrics(cells, arrays, dcvln_mirror=True)[k] for k in ("chamfer", "hausdorff")}
    write_predictions(PREDICTIONS_PATH, records)
    write_json(METRICS_PATH, metrics)
    table = format_table_markdown({m["label"]: m for m in metrics.values()},
                                  title=f"Waypoint predictors on {SPLIT} ({metrics['ours_gradient']['num_nodes']} nodes)")
    write_text(TABLE_PATH, table + "\n")
    n = len(arrays["scene_id"])
    if n and stage.figure_nodes > 0:
        from pipeline.viz.predictions import save_prediction_figures

        rng = np.random.default_rng(derived_seed(global_seed(params), "evaluate-figures"))
        idx = sorted(rng.choice(n, size=min(stage.figure_nodes, n), replace=False).tolist())
        save_prediction_figures(FIGURES_DIR, arrays, cells_by_row, idx)
    _log_mlflow(metrics, stage)
    print(table)
    print_summary("evaluate", {k: f"%Open {m['pct_open']:.1f}, Avg_Score {m['avg_score']:.2f}, d_C {m['chamfer']:.2f}"
                               for k, m in metrics.items()})


def _log_mlflow(metrics: dict, stage: EvaluateStage) -> None:
    import mlflow

    from pipeline.model.train import git_commit

    mlflow.set_tracking_uri(tracking_uri())
    mlflow.set_experiment("waypoint_predictor")
    with mlflow.start_run(run_name=f"{os.environ.get('DVC_EXP_NAME') or 'workspace'}:evaluate"):
        mlflow.set_tags({"stage": "evaluate", "git_commit": git_commit(), "dvc_exp_name": os.environ.get("DVC_EXP_NAME", "")})
        mlflow.log_params({f"decode.{k}": v for k, v in dataclasses.asdict(stage.decode).items()})
        for key, m in metrics.items():
            mlflow.log_metrics({f"{key}/{k}": float(v) for k, v in m.items() if isinstance(v, (int, float)) and np.isfinite(v)})
        for p in (METRICS_PATH, TABLE_PATH):
            mlflow.log_artifact(str(p))
        if FIGURES_DIR.is_dir():
            mlflow.log_artifacts(str(FIGURES_DIR), artifact_path="figures")


if __name__ == "__main__":
    main()
