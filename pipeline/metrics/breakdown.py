"""Per-bucket breakdown of paired waypoint-metric differences (where one predictor beats another).

Nodes are labelled by a feature (GT distance, number of neighbours, room type, near a door, ...);
for each bucket the difference ``metric_a - metric_b`` of two predictors scored on the same nodes
is recomputed by each metric's own definition (:class:`pipeline.metrics.waypoint.NodeContributions`
restricted to the bucket's nodes) with a cluster (scene) bootstrap interval on paired draws
(:func:`pipeline.metrics.waypoint.bootstrap_difference`). A bucket whose nodes come from fewer than
``min_clusters`` (3) clusters gets no interval (``low``/``high`` NaN, verdict ``too few scenes``):
one or two scenes say nothing about scenes. Scene-geometry helpers (room under a point, distance to doors, near a box)
read the procedural scenes' metadata (``data/scenes/scenes.json`` ``extra``: rooms with ``rects``
(x0, z0, x1, z1) and ``level``, doors with ``center`` and ``level``, stairs/ramps with ``bounds``);
metres, world y-up, (x, z) ground plane.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from pipeline.metrics.waypoint import NodeContributions, bootstrap_difference


def bin_labels(values: Sequence[float] | np.ndarray, edges: Sequence[float], names: Sequence[str] | None = None,
               missing: str = "n/a") -> np.ndarray:
    """Bucket label of each value: bin ``i`` is ``[edges[i], edges[i+1])``; values outside or NaN -> ``missing``.

    ``names`` (one per bin) default to ``"[lo, hi)"``.
    """
    e = np.asarray(edges, np.float64)
    if e.ndim != 1 or len(e) < 2 or np.any(np.diff(e) <= 0):
        raise ValueError(f"edges must be increasing with >= 2 entries, got {list(edges)}")
    labels = list(names) if names is not None else [f"[{a:g}, {b:g})" for a, b in zip(e[:-1], e[1:])]
    if len(labels) != len(e) - 1:
        raise ValueError(f"{len(labels)} names for {len(e) - 1} bins")
    v = np.asarray(values, np.float64).reshape(-1)
    idx = np.searchsorted(e, v, side="right") - 1
    ok = np.isfinite(v) & (idx >= 0) & (idx < len(labels))
    return np.array([labels[i] if good else missing for i, good in zip(idx, ok)], dtype=object)


def subset(contrib: NodeContributions, idx: np.ndarray) -> NodeContributions:
    """The contributions of nodes ``idx`` only (in that order)."""
    return NodeContributions({k: v[idx] for k, v in contrib.num.items()}, {k: v[idx] for k, v in contrib.den.items()})


def bucket_differences(
    a: NodeContributions,
    b: NodeContributions,
    buckets: Sequence[object] | np.ndarray,
    clusters: Sequence[object] | np.ndarray,
    keys: Sequence[str] = ("avg_score", "pct_open"),
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
    order: Sequence[str] | None = None,
    min_clusters: int = 3,
) -> dict[str, dict[str, Any]]:
    """Per bucket: node and cluster counts, each metric of ``a`` and ``b`` and the paired
    difference ``a - b`` with its cluster-bootstrap interval and a verdict (``tie`` when the
    interval contains 0). ``order`` lists buckets first (others follow, sorted). A bucket with
    fewer than ``min_clusters`` clusters gets no interval (two scenes resampled give only three
    distinct draws: no inference about scenes)."""
    lab = np.asarray(buckets, dtype=object).reshape(-1)
    cl = np.asarray(clusters, dtype=object).reshape(-1)
    if not len(lab) == len(cl) == len(a) == len(b):
        raise ValueError(f"lengths differ: {len(lab)} buckets, {len(cl)} clusters, {len(a)} / {len(b)} nodes")
    present = [str(x) for x in dict.fromkeys(lab.tolist())]
    names = [x for x in (order or []) if x in present] + sorted(x for x in present if x not in (order or []))
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        idx = np.flatnonzero(lab.astype(str) == name)
        sa, sb, sc = subset(a, idx), subset(b, idx), cl[idx]
        n_clusters = len(set(sc.tolist()))
        row: dict[str, Any] = {"nodes": int(len(idx)), "clusters": int(n_clusters)}
        for key in keys:
            ma, mb = sa.metric(key), sb.metric(key)
            if math.isnan(ma) or math.isnan(mb):
                est, lo, hi, verdict = math.nan, math.nan, math.nan, "no value"
            elif n_clusters < min_clusters:
                est, lo, hi, verdict = ma - mb, math.nan, math.nan, "too few scenes"
            else:
                est, lo, hi = bootstrap_difference(sa, sb, key, sc, n_boot, seed, level)
                verdict = "tie" if lo <= 0.0 <= hi else ("a higher" if lo > 0 else "b higher")
            row[key] = {"a": ma, "b": mb, "difference": est, "low": lo, "high": hi, "verdict": verdict}
        out[name] = row
    return out


def room_at(rooms: Sequence[Mapping[str, Any]], xz: Sequence[float], level: int) -> str | None:
    """Type of the room whose rectangles (x0, z0, x1, z1) contain ``xz`` on ``level`` (None: no room,
    e.g. inside a doorway's wall gap)."""
    x, z = float(xz[0]), float(xz[1])
    for room in rooms:
        if int(room.get("level", 0)) != level:
            continue
        for x0, z0, x1, z1 in room.get("rects", []):
            if min(x0, x1) <= x <= max(x0, x1) and min(z0, z1) <= z <= max(z0, z1):
                return str(room["type"])
    return None


def distance_to_doors(doors: Sequence[Mapping[str, Any]], xz: Sequence[float], level: int) -> float:
    """Horizontal distance (m) from ``xz`` to the nearest doorway centre on ``level`` (inf: none)."""
    d = [math.hypot(float(dr["center"][0]) - float(xz[0]), float(dr["center"][2]) - float(xz[1]))
         for dr in doors if int(dr.get("level", 0)) == level]
    return min(d) if d else math.inf


def near_box(bounds: Sequence[Sequence[float]], point: Sequence[float], margin: float, vertical: float = 0.5) -> bool:
    """Whether ``point`` (x, y, z) lies within ``margin`` m (horizontally) of the box ``bounds``
    ([[x0, y0, z0], [x1, y1, z1]]) and between its bottom and top (``vertical`` m of slack)."""
    lo, hi = np.asarray(bounds[0], np.float64), np.asarray(bounds[1], np.float64)
    p = np.asarray(point, np.float64).reshape(3)
    dx = max(lo[0] - p[0], 0.0, p[0] - hi[0])
    dz = max(lo[2] - p[2], 0.0, p[2] - hi[2])
    return bool(math.hypot(dx, dz) <= margin and lo[1] - vertical <= p[1] <= hi[1] + vertical)


def level_of(y: float, levels: Sequence[float]) -> int:
    """Index of the storey whose floor height (m) is nearest to ``y`` (0 without levels)."""
    return int(np.argmin(np.abs(np.asarray(levels, np.float64) - y))) if len(levels) else 0


def gt_pick_offsets(cells: np.ndarray, gt_cells: np.ndarray, num_angles: int = 120) -> np.ndarray:
    """For each GT cell ``(row, col)``, the offset ``(|d_row|, |d_col|)`` to the pick nearest in
    angle among the picks within 2 columns (rows circular); ``(-1, -1)`` where no pick is within 2
    columns. ``cells``: (k, 2) picks; ``gt_cells``: (g, 2). Returns (g, 2) int64."""
    c = np.asarray(cells, np.int64).reshape(-1, 2)
    g = np.asarray(gt_cells, np.int64).reshape(-1, 2)
    out = np.full((len(g), 2), -1, np.int64)
    if not len(c):
        return out
    dr = np.abs(g[:, None, 0] - c[None, :, 0])
    dr = np.minimum(dr, num_angles - dr)
    dc = np.abs(g[:, None, 1] - c[None, :, 1])
    dr = np.where(dc <= 2, dr, np.iinfo(np.int64).max)
    j = dr.argmin(axis=1)
    ok = dr[np.arange(len(g)), j] < np.iinfo(np.int64).max
    out[ok, 0] = dr[np.arange(len(g)), j][ok]
    out[ok, 1] = dc[np.arange(len(g)), j][ok]
    return out


def gt_hits(cells: np.ndarray, gt_cells: np.ndarray, rows: int = 1, cols: int = 2, num_angles: int = 120) -> np.ndarray:
    """(g,) bool: a pick lies within ``rows`` angle rows (circular) and ``cols`` columns of each GT
    cell (the default box is where the peak-10 target is >= 10 exp(-1) ~ 3.7 with sigma (1, 2))."""
    c = np.asarray(cells, np.int64).reshape(-1, 2)
    g = np.asarray(gt_cells, np.int64).reshape(-1, 2)
    if not len(c) or not len(g):
        return np.zeros(len(g), bool)
    dr = np.abs(g[:, None, 0] - c[None, :, 0])
    dr = np.minimum(dr, num_angles - dr)
    dc = np.abs(g[:, None, 1] - c[None, :, 1])
    return ((dr <= rows) & (dc <= cols)).any(axis=1)
