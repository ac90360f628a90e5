"""Stage ``evaluate_holdout``: every trained predictor and baseline on the held-out real meshes.

The same code as the ``evaluate`` stage (:func:`pipeline.stages.evaluate.run`) on the
``holdout_data`` workspace's table data/holdout/data/waypoints/holdout.parquet (depth panoramas
under data/holdout/): reports/waypoint_metrics_holdout.json (DVC metrics: five metrics and their
scene-bootstrap CI per row), reports/waypoint_metrics_holdout_detail.json,
reports/waypoint_table_holdout.md, data/predictions_holdout/holdout.parquet, figures, one MLflow run.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.stages.common import stage_params
from pipeline.stages.evaluate import EvalPaths, run
from pipeline.stages.holdout_data import HOLDOUT_DIR, SPLIT, TABLE

PATHS = EvalPaths(
    table=HOLDOUT_DIR / TABLE,
    panorama_root=HOLDOUT_DIR,
    metrics=Path("reports/waypoint_metrics_holdout.json"),
    detail=Path("reports/waypoint_metrics_holdout_detail.json"),
    table_md=Path("reports/waypoint_table_holdout.md"),
    predictions=Path(f"data/predictions_holdout/{SPLIT}.parquet"),
    figures=Path("reports/figures/predictions_holdout"),
    name=f"{SPLIT} (real meshes, never trained on)",
    thresholds_from=Path("reports/waypoint_metrics_detail.json"),  # thresholds the evaluate stage chose on train
    map_params=HOLDOUT_DIR / "params.yaml",  # the holdout workspace's params (its embodiment and map settings)
)


def main() -> None:
    run(stage_params(), PATHS, stage_name="evaluate_holdout")


if __name__ == "__main__":
    main()
