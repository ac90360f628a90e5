"""Per-bucket paired differences and the scene-geometry helpers of the Avg_Score diagnosis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.metrics.breakdown import (bin_labels, bucket_differences, distance_to_doors, level_of, near_box,
                                        room_at, subset)
from pipeline.metrics.waypoint import NodeContributions


def contributions(score: list[float], n_open: list[float], n_picks: list[float]) -> NodeContributions:
    s = np.asarray(score, np.float64)
    ones = np.ones(len(s))
    return NodeContributions({"avg_score": s, "pct_open": 100.0 * np.asarray(n_open, np.float64)},
                             {"avg_score": ones, "pct_open": np.asarray(n_picks, np.float64)})


def test_bin_labels_edges_names_and_missing() -> None:
    got = bin_labels([0.1, 1.25, 2.5, math.nan, 5.0, -1.0], [0.0, 1.25, 2.25, 3.25], ["near", "mid", "far"])
    assert got.tolist() == ["near", "mid", "far", "n/a", "n/a", "n/a"]
    assert bin_labels([0.5], [0, 1]).tolist() == ["[0, 1)"]
    with pytest.raises(ValueError):
        bin_labels([1.0], [1.0, 0.0])
    with pytest.raises(ValueError):
        bin_labels([1.0], [0.0, 1.0, 2.0], ["one"])


def test_bucket_differences_per_bucket_paired_and_pooled() -> None:
    # bucket "x": a beats b by exactly 1 at every node of 3 scenes; "y": equal; "z": one scene only
    a = contributions([3, 4, 5, 2, 2, 2, 7], [2, 1, 1, 1, 1, 0, 1], [4, 1, 2, 1, 1, 1, 1])
    b = contributions([2, 3, 4, 2, 2, 2, 1], [1, 1, 1, 1, 1, 0, 0], [4, 1, 2, 1, 1, 1, 1])
    buckets = ["x", "x", "x", "y", "y", "y", "z"]
    scenes = ["s0", "s1", "s2", "s0", "s1", "s2", "s0"]
    out = bucket_differences(a, b, buckets, scenes, n_boot=300, seed=1, order=["y"])
    assert list(out) == ["y", "x", "z"]
    x = out["x"]
    assert (x["nodes"], x["clusters"]) == (3, 3)
    assert x["avg_score"]["difference"] == pytest.approx(1.0)
    assert x["avg_score"]["low"] == pytest.approx(1.0) and x["avg_score"]["high"] == pytest.approx(1.0)
    assert x["avg_score"]["verdict"] == "a higher"
    # %Open pools the bucket's waypoints: a 4 of 7 open, b 3 of 7 (not a mean of per-node shares)
    assert x["pct_open"]["a"] == pytest.approx(400 / 7) and x["pct_open"]["b"] == pytest.approx(300 / 7)
    y = out["y"]["avg_score"]
    assert y["difference"] == 0.0 and y["verdict"] == "tie"
    z = out["z"]["avg_score"]
    assert z["difference"] == pytest.approx(6.0) and z["verdict"] == "too few scenes" and math.isnan(z["low"])
    two = bucket_differences(a, b, buckets, ["s0", "s1", "s1", "s0", "s1", "s2", "s0"], n_boot=300, seed=1)
    assert two["x"]["avg_score"]["verdict"] == "too few scenes"  # 2 scenes: no interval
    assert bucket_differences(a, b, buckets, scenes, n_boot=300, seed=1, min_clusters=1)["z"]["avg_score"]["low"] == 6.0


def test_bucket_differences_interval_widens_with_disagreeing_scenes() -> None:
    a = contributions([5, 1, 5, 1], [1] * 4, [1] * 4)
    b = contributions([1, 5, 1, 5], [1] * 4, [1] * 4)
    out = bucket_differences(a, b, ["all"] * 4, ["s0", "s1", "s2", "s3"], n_boot=500, seed=0)["all"]["avg_score"]
    assert out["difference"] == 0.0 and out["low"] < -1.0 and out["high"] > 1.0 and out["verdict"] == "tie"


def test_bucket_differences_checks_lengths_and_subset_keeps_order() -> None:
    a = contributions([1, 2, 3], [1, 1, 1], [1, 1, 1])
    with pytest.raises(ValueError, match="lengths"):
        bucket_differences(a, a, ["x", "y"], ["s", "s", "s"])
    assert subset(a, np.array([2, 0])).num["avg_score"].tolist() == [3.0, 1.0]


def test_scene_geometry_helpers() -> None:
    rooms = [{"type": "kitchen", "level": 0, "rects": [[0, 0, 4, 3]]},
             {"type": "hallway", "level": 0, "rects": [[4, 0, 10, 1.5], [8, 1.5, 10, 6]]},
             {"type": "bedroom", "level": 1, "rects": [[0, 0, 4, 3]]}]
    assert room_at(rooms, (1.0, 1.0), 0) == "kitchen"
    assert room_at(rooms, (1.0, 1.0), 1) == "bedroom"
    assert room_at(rooms, (9.0, 5.0), 0) == "hallway"  # second rectangle of an L-shaped room
    assert room_at(rooms, (6.0, 5.0), 0) is None
    doors = [{"center": [4.0, 0.0, 1.0], "level": 0}, {"center": [2.0, 3.2, 3.0], "level": 1}]
    assert distance_to_doors(doors, (4.0, 2.0), 0) == pytest.approx(1.0)
    assert distance_to_doors(doors, (2.0, 2.0), 1) == pytest.approx(1.0)
    assert distance_to_doors(doors, (2.0, 2.0), 2) == math.inf
    stairs = [[1.0, 0.0, 8.0], [6.0, 3.2, 9.0]]
    assert near_box(stairs, (3.0, 0.0, 7.5), 1.0)  # 0.5 m in front of the flight
    assert not near_box(stairs, (3.0, 0.0, 6.5), 1.0)  # 1.5 m away
    assert not near_box(stairs, (3.0, 6.4, 8.5), 1.0)  # a storey above the top
    assert level_of(3.1, [0.0, 3.17]) == 1 and level_of(0.2, [0.0, 3.17]) == 0 and level_of(1.0, []) == 0


def test_gt_pick_offsets_and_hits() -> None:
    from pipeline.metrics.breakdown import gt_hits, gt_pick_offsets

    picks = np.array([[0, 5], [30, 2], [62, 8]])
    gt = np.array([[119, 6], [33, 3], [60, 4], [10, 11]])
    off = gt_pick_offsets(picks, gt)
    # across the seam; nearest in angle among picks within 2 columns; none within 2 columns
    assert off.tolist() == [[1, 1], [3, 1], [30, 2], [-1, -1]]
    assert gt_hits(picks, gt).tolist() == [True, False, False, False]
    assert gt_hits(picks, gt, rows=3).tolist() == [True, True, False, False]
    assert gt_hits(np.zeros((0, 2)), gt).tolist() == [False] * 4
    assert gt_pick_offsets(np.zeros((0, 2)), gt).tolist() == [[-1, -1]] * 4
