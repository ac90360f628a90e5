"""Waypoint-prediction metrics (DC-VLN definitions) and the Table III report writer."""

from pipeline.metrics.waypoint import (
    METRIC_KEYS,
    PUBLISHED_TABLE_III,
    avg_score,
    chamfer_distance,
    delta_abs,
    delta_signed,
    format_table_markdown,
    hausdorff_distance,
    pct_open,
    pct_open_node_mean,
    predicted_positions,
    waypoint_metrics,
)

__all__ = [
    "METRIC_KEYS",
    "PUBLISHED_TABLE_III",
    "avg_score",
    "chamfer_distance",
    "delta_abs",
    "delta_signed",
    "format_table_markdown",
    "hausdorff_distance",
    "pct_open",
    "pct_open_node_mean",
    "predicted_positions",
    "waypoint_metrics",
]
