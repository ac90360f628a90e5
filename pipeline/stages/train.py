"""Stage ``train@<variant>``: train one waypoint predictor -> models/<variant>/{best,last}.ckpt.

Variants (``train.variants`` in params.yaml) override the shared ``train.common`` settings:
``obstacle_gradient`` (the paper's model on the gradient map), ``obstacle_height`` (the same
model on the fixed-height map) and ``depth`` (DC-VLN/ETPNav-style depth-input baseline).
Every run is logged to MLflow (explicit SQLite URI, ``MLFLOW_TRACKING_URI`` or ./mlflow.db).
"""

from __future__ import annotations

import copy
import os
import sys
from pathlib import Path
from typing import Any

from pipeline.io import write_json
from pipeline.model.lightning_module import TrainConfig
from pipeline.model.train import train_predictor
from pipeline.params import ParamsError, build, embodiment, section
from pipeline.stages.common import derived_seed, global_seed, print_summary, stage_params

MODELS_DIR = Path("models")
WAYPOINTS_DIR = Path("data/waypoints")
# The DVC metrics of a training run (reports/training/<variant>/summary.json); everything else
# the run reports goes to run.json beside it.
SUMMARY_KEYS = ("val_avg_score", "val_open")


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``override`` on top of ``base``, recursively for nested mappings."""
    out = copy.deepcopy(base)
    for k, v in override.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def tracking_uri() -> str:
    """The MLflow tracking URI: ``MLFLOW_TRACKING_URI`` if set, else ``sqlite:///<repo>/mlflow.db``."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path('mlflow.db').resolve()}"


def variant_config(params: dict[str, Any], variant: str) -> TrainConfig:
    train = section(params, "train")
    variants = train.get("variants", {})
    if variant not in variants:
        raise ParamsError(f"params.yaml: train.variants: no variant {variant!r}; have {sorted(variants)}")
    values = deep_merge(train.get("common", {}), variants[variant])
    values["name"] = variant
    seed = values.get("seed")  # train.common.seed / train.variants.<v>.seed; null = derived per variant
    if seed is None:
        values["seed"] = derived_seed(global_seed(params), "train", variant) % (2**31)
    elif isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ParamsError(f"params.yaml: train.common.seed: expected null or a non-negative integer, got {seed!r}")
    values.setdefault("data", {})["max_depth"] = embodiment(params).max_depth
    return build(TrainConfig, values, f"train.variants.{variant}")


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        raise SystemExit("usage: python -m pipeline.stages.train <variant>")
    variant = args[0]
    params = stage_params()
    cfg = variant_config(params, variant)
    run_name = f"{os.environ.get('DVC_EXP_NAME') or 'workspace'}:{variant}"
    result = train_predictor(cfg, WAYPOINTS_DIR / "train.parquet", WAYPOINTS_DIR / "val_unseen.parquet",
                             MODELS_DIR / variant, tracking_uri(), run_name)
    run = {k.replace("/", "_"): v for k, v in result["metrics"].items()}
    run["mlflow_run_id"] = result["run_id"]
    write_json(Path(cfg.csv_dir) / variant / "run.json", run)
    write_json(Path(cfg.csv_dir) / variant / "summary.json", run_summary(run))
    print_summary(f"train {variant}", run)


def run_summary(run: dict[str, Any]) -> dict[str, Any]:
    """The few numbers of a training run compared across experiments (``SUMMARY_KEYS``)."""
    return {k: run[k] for k in SUMMARY_KEYS if k in run}


if __name__ == "__main__":
    main()
