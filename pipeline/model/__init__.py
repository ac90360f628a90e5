"""Waypoint predictors (obstacle-map transformer, depth baseline, learning-free reference), decoding and training."""

from pipeline.model.decoding import DecodeConfig, Waypoints, decode, linear_reachability_mask, nms
from pipeline.model.depth_baseline import DepthBaseline, DepthBaselineConfig
from pipeline.model.predictor import ObstaclePredictor, ObstaclePredictorConfig
from pipeline.model.reference import ReferenceConfig, ReferencePredictor

__all__ = [
    "DecodeConfig",
    "DepthBaseline",
    "DepthBaselineConfig",
    "ObstaclePredictor",
    "ObstaclePredictorConfig",
    "ReferenceConfig",
    "ReferencePredictor",
    "Waypoints",
    "decode",
    "linear_reachability_mask",
    "nms",
]
