"""Waypoint-prediction metrics, as DC-VLN / wz0919 ``eval.py`` codes them.

Inputs are per-node predicted waypoint cells ``(row, col)`` on the 120 x 12 polar grid (see
:mod:`pipeline.conventions`) and the waypoint-table arrays (``position`` (N, 3), ``heading`` (N,),
``open_mask`` (N, 120, 12) uint8 1 = open, ``target`` (N, 120, 12) peak-10 heatmap,
``target_positions`` list of (k, 2) raw neighbour (x, z)).

Definitions (reference ``waypoint-predictors.md`` §5):

* ``pct_open``: percent of predicted waypoints with ``open_mask[row, col] == 1``, **pooled** over
  all waypoints of all nodes (not a per-node mean; :func:`pct_open_node_mean` gives that one).
* ``avg_score``: mean over nodes of ``sum(target[cells]) / #cells`` on the peak-10 heatmap.
* ``chamfer`` (d_C) = 0.5 (mean_pred min_gt + mean_gt min_pred) and ``hausdorff`` (d_H) =
  max(max_pred min_gt, max_gt min_pred), metres on the (x, z) plane against the raw
  ``target_positions``, averaged over nodes. ``avg_pred_distance`` = mean_gt min_pred (one-sided).
* ``delta_signed`` = mean(#pred - #GT) with #GT = len(target_positions) (DC-VLN codes it signed,
  although the paper calls it |Δ|); ``delta_abs`` = mean |#pred - #GT|.

Predicted positions use :func:`pipeline.conventions.cell_to_world` (correct geometry). With
``dcvln_mirror=True`` they are rebuilt as DC-VLN's eval does, ``cp_x = +sin(phi) r``,
``cp_z = cos(phi) r`` with ``phi = heading + row angle`` (DC-VLN's nodes have heading 0), i.e. the
prediction is mirrored in x about the node: this reproduces the suspected x-mirror bug for
comparison only. It changes d_C / d_H / avg_pred_distance, nothing else.

Edge cases (not reachable in DC-VLN, whose NMS always returns >= 1 waypoint and whose nodes all
have >= 1 target): nodes with no predicted waypoint are left out of avg_score, d_C and d_H; nodes
without target positions are left out of d_C and d_H; both still count in Δ. DC-VLN collapses
several NMS picks on one angle row to that row's argmax; here every given cell is one waypoint.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from pipeline import conventions as cv

METRIC_KEYS = (
    "delta_signed",
    "delta_abs",
    "pct_open",
    "avg_score",
    "chamfer",
    "hausdorff",
    "num_nodes",
    "num_waypoints",
)


def as_cells(cells: Any) -> np.ndarray:
    """Validate one node's cells as an (k, 2) int64 array of (row, col) inside the grid."""
    arr = np.asarray(cells, dtype=np.int64).reshape(-1, 2) if np.size(cells) else np.zeros((0, 2), np.int64)
    if arr.size and (
        (arr[:, 0] < 0).any() or (arr[:, 0] >= cv.NUM_ANGLES).any()
        or (arr[:, 1] < 0).any() or (arr[:, 1] >= cv.NUM_DISTANCES).any()
    ):
        raise ValueError(f"waypoint cells outside the {cv.NUM_ANGLES}x{cv.NUM_DISTANCES} grid: {arr.tolist()}")
    return arr


def predicted_positions(
    position: np.ndarray, heading: float, cells: np.ndarray, dcvln_mirror: bool = False
) -> np.ndarray:
    """World (x, z) of one node's predicted cells: (k, 2).

    ``position`` is the node's (x, y, z) or (x, z). ``dcvln_mirror`` reproduces DC-VLN's eval
    geometry ``(+sin, cos)`` instead of the correct ``(-sin, cos)``.
    """
    pos = np.asarray(position, dtype=np.float64).reshape(-1)
    src = pos[[0, 2]] if pos.size == 3 else pos[:2]
    cells = as_cells(cells)
    if not dcvln_mirror:
        return cv.cell_to_world(src, heading, cells[:, 0], cells[:, 1]).reshape(-1, 2)
    phi = heading + cv.row_angle(cells[:, 0])
    r = cv.column_distance(cells[:, 1])
    return np.stack([src[0] + np.sin(phi) * r, src[1] + np.cos(phi) * r], axis=-1).reshape(-1, 2)


def pairwise_distances(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Euclidean distances (n_pred, n_gt) between two (.., 2) point sets."""
    p = np.asarray(pred, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(gt, dtype=np.float64).reshape(-1, 2)
    return np.linalg.norm(p[:, None, :] - g[None, :, :], axis=-1)


def chamfer_distance(pred: np.ndarray, gt: np.ndarray) -> float:
    """d_C = 0.5 (mean_pred min_gt + mean_gt min_pred); nan if either set is empty."""
    d = pairwise_distances(pred, gt)
    if d.size == 0:
        return math.nan
    return float(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()))


def hausdorff_distance(pred: np.ndarray, gt: np.ndarray) -> float:
    """d_H = max(max_pred min_gt, max_gt min_pred); nan if either set is empty."""
    d = pairwise_distances(pred, gt)
    if d.size == 0:
        return math.nan
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def pred_to_gt_distance(pred: np.ndarray, gt: np.ndarray) -> float:
    """DC-VLN ``avg_pred_distance`` for one node: mean_gt min_pred; nan if a set is empty."""
    d = pairwise_distances(pred, gt)
    if d.size == 0:
        return math.nan
    return float(d.min(axis=0).mean())


def pct_open(pred_cells_per_node: Sequence[np.ndarray], open_masks: np.ndarray) -> float:
    """Percent of predicted waypoints on open cells, pooled over all nodes' waypoints."""
    n_open = n_all = 0
    for cells, mask in zip(pred_cells_per_node, open_masks, strict=True):
        c = as_cells(cells)
        n_open += int((np.asarray(mask)[c[:, 0], c[:, 1]] == 1).sum())
        n_all += len(c)
    return 100.0 * n_open / n_all if n_all else math.nan


def pct_open_node_mean(pred_cells_per_node: Sequence[np.ndarray], open_masks: np.ndarray) -> float:
    """Per-node mean of the open percentage (NOT DC-VLN's definition; for comparison)."""
    vals = []
    for cells, mask in zip(pred_cells_per_node, open_masks, strict=True):
        c = as_cells(cells)
        if len(c):
            vals.append(100.0 * float((np.asarray(mask)[c[:, 0], c[:, 1]] == 1).mean()))
    return float(np.mean(vals)) if vals else math.nan


def node_score(cells: np.ndarray, target: np.ndarray) -> float:
    """Sum of the peak-10 target at the cells divided by #cells; nan for no cells."""
    c = as_cells(cells)
    if not len(c):
        return math.nan
    return float(np.asarray(target, dtype=np.float64)[c[:, 0], c[:, 1]].sum() / len(c))


def avg_score(pred_cells_per_node: Sequence[np.ndarray], targets: np.ndarray) -> float:
    """DC-VLN ``avg_wayscore``: mean over nodes (with >= 1 waypoint) of :func:`node_score`."""
    vals = [node_score(c, t) for c, t in zip(pred_cells_per_node, targets, strict=True)]
    vals = [v for v in vals if not math.isnan(v)]
    return float(np.mean(vals)) if vals else math.nan


def count_deltas(
    pred_cells_per_node: Sequence[np.ndarray], target_positions: Sequence[np.ndarray]
) -> np.ndarray:
    """Per-node #pred - #GT (GT = len(target_positions)) as an int array."""
    return np.array(
        [len(as_cells(c)) - len(np.asarray(t).reshape(-1, 2)) for c, t in zip(pred_cells_per_node, target_positions, strict=True)],
        dtype=np.int64,
    )


def delta_signed(pred_cells_per_node: Sequence[np.ndarray], target_positions: Sequence[np.ndarray]) -> float:
    """Mean signed count difference, as DC-VLN codes ``avg_num_delta``."""
    d = count_deltas(pred_cells_per_node, target_positions)
    return float(d.mean()) if d.size else math.nan


def delta_abs(pred_cells_per_node: Sequence[np.ndarray], target_positions: Sequence[np.ndarray]) -> float:
    """Mean absolute count difference |#pred - #GT|."""
    d = count_deltas(pred_cells_per_node, target_positions)
    return float(np.abs(d).mean()) if d.size else math.nan


def _nanmean(values: list[float]) -> float:
    vals = [v for v in values if not math.isnan(v)]
    return float(np.mean(vals)) if vals else math.nan


def geometry_metrics(
    pred_cells_per_node: Sequence[np.ndarray],
    positions: np.ndarray,
    headings: np.ndarray,
    target_positions: Sequence[np.ndarray],
    dcvln_mirror: bool = False,
) -> dict[str, float]:
    """Node-averaged chamfer, hausdorff and avg_pred_distance (metres) plus nodes used."""
    ch, ha, pd = [], [], []
    for cells, pos, h, gt in zip(pred_cells_per_node, positions, headings, target_positions, strict=True):
        pred = predicted_positions(pos, float(h), cells, dcvln_mirror=dcvln_mirror)
        ch.append(chamfer_distance(pred, gt))
        ha.append(hausdorff_distance(pred, gt))
        pd.append(pred_to_gt_distance(pred, gt))
    return {
        "chamfer": _nanmean(ch),
        "hausdorff": _nanmean(ha),
        "avg_pred_distance": _nanmean(pd),
        "num_nodes_geometry": int(sum(not math.isnan(v) for v in ch)),
    }


def _check_arrays(pred_cells_per_node: Sequence[np.ndarray], arrays: Mapping[str, Any]) -> int:
    missing = [k for k in ("position", "heading", "open_mask", "target", "target_positions") if k not in arrays]
    if missing:
        raise ValueError(f"waypoint arrays lack key(s) {missing}")
    n = len(pred_cells_per_node)
    for key in ("position", "heading", "open_mask", "target", "target_positions"):
        if len(arrays[key]) != n:
            raise ValueError(f"waypoint arrays '{key}' has {len(arrays[key])} nodes, predictions have {n}")
    for key in ("open_mask", "target"):
        shape = np.shape(arrays[key])[1:]
        if n and shape != (cv.NUM_ANGLES, cv.NUM_DISTANCES):
            raise ValueError(f"waypoint arrays '{key}' must be (N, 120, 12), got {np.shape(arrays[key])}")
    return n


def waypoint_metrics(
    pred_cells_per_node: Sequence[np.ndarray], arrays: Mapping[str, Any], dcvln_mirror: bool = False
) -> dict[str, float | int]:
    """All DC-VLN waypoint metrics for aligned per-node predictions and waypoint arrays.

    Returns :data:`METRIC_KEYS` plus ``pct_open_node_mean``, ``avg_pred_distance``,
    ``num_nodes_geometry``, ``num_empty_nodes`` and ``dcvln_mirror``.
    """
    n = _check_arrays(pred_cells_per_node, arrays)
    cells = [as_cells(c) for c in pred_cells_per_node]
    gt = [np.asarray(t, dtype=np.float64).reshape(-1, 2) for t in arrays["target_positions"]]
    geo = geometry_metrics(cells, np.asarray(arrays["position"]), np.asarray(arrays["heading"]), gt, dcvln_mirror)
    out: dict[str, float | int] = {
        "delta_signed": delta_signed(cells, gt),
        "delta_abs": delta_abs(cells, gt),
        "pct_open": pct_open(cells, arrays["open_mask"]),
        "avg_score": avg_score(cells, arrays["target"]),
        "chamfer": geo["chamfer"],
        "hausdorff": geo["hausdorff"],
        "num_nodes": n,
        "num_waypoints": int(sum(len(c) for c in cells)),
        "pct_open_node_mean": pct_open_node_mean(cells, arrays["open_mask"]),
        "avg_pred_distance": geo["avg_pred_distance"],
        "num_nodes_geometry": geo["num_nodes_geometry"],
        "num_empty_nodes": int(sum(len(c) == 0 for c in cells)),
        "dcvln_mirror": bool(dcvln_mirror),
    }
    return out


# ----------------------------------------------------------------------------------------------
# Per-node contributions and bootstrap confidence intervals

#: The five metrics of the paper's Table III, in its column order.
HEADLINE_KEYS = ("delta_abs", "pct_open", "avg_score", "chamfer", "hausdorff")


@dataclasses.dataclass(frozen=True)
class NodeContributions:
    """Every headline metric as a ratio of per-node sums: ``metric = sum(num[i]) / sum(den[i])``.

    ``num[key]`` / ``den[key]`` are (N,) float64 arrays in node order. This reproduces each
    metric's own definition exactly on any multiset of nodes: ``pct_open`` pools waypoints
    (num = 100 * open waypoints, den = waypoints), ``avg_score``/``chamfer``/``hausdorff`` average
    over the nodes that have a value (den = 1 there, 0 elsewhere), ``delta_*`` over all nodes.
    """

    num: dict[str, np.ndarray]
    den: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(next(iter(self.den.values())))

    def metric(self, key: str, idx: np.ndarray | None = None) -> float:
        """The metric on nodes ``idx`` (with repeats; all nodes if None); nan if the denominator is 0."""
        num, den = self.num[key], self.den[key]
        if idx is not None:
            num, den = num[idx], den[idx]
        d = float(den.sum())
        return float(num.sum()) / d if d > 0 else math.nan


def node_contributions(
    pred_cells_per_node: Sequence[np.ndarray], arrays: Mapping[str, Any], dcvln_mirror: bool = False
) -> NodeContributions:
    """Per-node numerators and denominators of :data:`HEADLINE_KEYS` and ``delta_signed``."""
    n = _check_arrays(pred_cells_per_node, arrays)
    cells = [as_cells(c) for c in pred_cells_per_node]
    gt = [np.asarray(t, dtype=np.float64).reshape(-1, 2) for t in arrays["target_positions"]]
    counts = np.array([len(c) for c in cells], np.float64)
    deltas = counts - np.array([len(g) for g in gt], np.float64)
    n_open = np.array([float((np.asarray(m)[c[:, 0], c[:, 1]] == 1).sum()) for c, m in zip(cells, arrays["open_mask"])],
                      np.float64).reshape(n)
    score = np.array([node_score(c, t) for c, t in zip(cells, arrays["target"])], np.float64).reshape(n)
    positions, headings = np.asarray(arrays["position"]), np.asarray(arrays["heading"])
    ch = np.full(n, math.nan)
    ha = np.full(n, math.nan)
    for i, (c, g) in enumerate(zip(cells, gt)):
        pred = predicted_positions(positions[i], float(headings[i]), c, dcvln_mirror=dcvln_mirror)
        ch[i], ha[i] = chamfer_distance(pred, g), hausdorff_distance(pred, g)
    ones = np.ones(n, np.float64)

    def valued(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ok = ~np.isnan(v)
        return np.where(ok, v, 0.0), ok.astype(np.float64)

    num, den = {}, {}
    num["delta_abs"], den["delta_abs"] = np.abs(deltas), ones
    num["delta_signed"], den["delta_signed"] = deltas, ones.copy()
    num["pct_open"], den["pct_open"] = 100.0 * n_open, counts
    for key, v in (("avg_score", score), ("chamfer", ch), ("hausdorff", ha)):
        num[key], den[key] = valued(v)
    return NodeContributions(num, den)


def bootstrap_metrics(
    contrib: NodeContributions,
    clusters: Sequence[object] | np.ndarray | None = None,
    keys: Sequence[str] = HEADLINE_KEYS,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> dict[str, tuple[float, float, float]]:
    """``{key: (estimate, low, high)}``: percentile bootstrap CIs of each metric.

    Resamples nodes, or whole clusters (scenes: ``clusters`` holds each node's scene id) with
    :func:`pipeline.metrics.bootstrap.bootstrap_ci`, and recomputes each metric's ratio of sums
    on the drawn nodes, so every interval follows the metric's own definition. The same seed
    gives the same draws for every key and every predictor (paired resamples).
    """
    from pipeline.metrics.bootstrap import bootstrap_ci

    n = len(contrib)
    idx = np.arange(n, dtype=np.float64)
    out: dict[str, tuple[float, float, float]] = {}
    for key in keys:
        if n == 0 or contrib.den[key].sum() == 0:
            out[key] = (math.nan, math.nan, math.nan)
            continue
        out[key] = bootstrap_ci(idx, clusters=clusters, n_boot=n_boot, seed=seed, level=level,
                                statistic=lambda i, k=key: contrib.metric(k, i.astype(np.int64)))
    return out


def bootstrap_difference(
    a: NodeContributions,
    b: NodeContributions,
    key: str,
    clusters: Sequence[object] | np.ndarray | None = None,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float, float]:
    """Paired bootstrap CI of ``metric_a - metric_b`` on the same nodes (same draws for both)."""
    from pipeline.metrics.bootstrap import bootstrap_ci

    if len(a) != len(b):
        raise ValueError(f"paired difference needs the same nodes: {len(a)} vs {len(b)}")
    idx = np.arange(len(a), dtype=np.float64)

    def diff(i: np.ndarray) -> float:
        j = i.astype(np.int64)
        return a.metric(key, j) - b.metric(key, j)

    return bootstrap_ci(idx, clusters=clusters, n_boot=n_boot, seed=seed, level=level, statistic=diff)


# ----------------------------------------------------------------------------------------------
# Report: the paper's Table III layout

#: Table III of the paper (val-unseen of the MP3D ground-truth graph), copied from the .tex.
PUBLISHED_TABLE_III: dict[str, dict[str, float]] = {
    "DC-VLN (RGB-D)": {"delta_abs": 1.40, "pct_open": 79.86, "avg_score": 1.30, "chamfer": 1.07, "hausdorff": 2.00},
    "ETPNav (depth)": {"delta_abs": 1.39, "pct_open": 84.05, "avg_score": 1.40, "chamfer": 1.04, "hausdorff": 2.01},
    "SmartWay (RGB-D)": {"delta_abs": 1.41, "pct_open": 87.26, "avg_score": 1.48, "chamfer": 1.03, "hausdorff": 1.96},
    "Paper's predictor (obstacle map)": {"delta_abs": 1.41, "pct_open": 90.18, "avg_score": 1.56, "chamfer": 1.02, "hausdorff": 2.00},
}
PUBLISHED_NOTE = "published, MP3D (not comparable)"
TABLE_COLUMNS = (("delta_abs", r"\|Δ\|"), ("pct_open", "%Open ↑"), ("avg_score", "Avg_Score ↑"),
                 ("chamfer", "d_C ↓"), ("hausdorff", "d_H ↓"))


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{float(value):.2f}"


def _fmt_ci(m: Mapping[str, Any], key: str) -> str:
    """``value`` or ``value [low, high]`` when the row carries ``<key>_low`` / ``<key>_high``."""
    lo, hi = m.get(f"{key}_low"), m.get(f"{key}_high")
    if lo is None or hi is None:
        return _fmt(m.get(key))
    return f"{_fmt(m.get(key))} [{_fmt(lo)}, {_fmt(hi)}]"


def format_table_markdown(
    rows: Mapping[str, Mapping[str, Any]], include_published: bool = True, title: str | None = None,
    notes: Sequence[str] = (),
) -> str:
    """Markdown table in the paper's Table III layout: one row per predictor.

    A row with ``<key>_low`` / ``<key>_high`` shows ``value [low, high]`` (a confidence interval).
    The ``|Δ|`` column (pipes escaped) shows ``delta_abs``; the signed Δ (DC-VLN's coded value)
    of our rows is listed under the table. Published rows are appended, marked as not comparable.
    """
    header = "| Model | " + " | ".join(h for _, h in TABLE_COLUMNS) + " |"
    sep = "|---|" + "---:|" * len(TABLE_COLUMNS)
    lines = ([f"**{title}**", ""] if title else []) + [header, sep]
    for name, m in rows.items():
        lines.append(f"| {name} | " + " | ".join(_fmt_ci(m, k) for k, _ in TABLE_COLUMNS) + " |")
    if include_published:
        for name, m in PUBLISHED_TABLE_III.items():
            lines.append(f"| {name} — *{PUBLISHED_NOTE}* | " + " | ".join(_fmt(m.get(k)) for k, _ in TABLE_COLUMNS) + " |")
    lines.append("")
    count_notes = [f"{name}: signed Δ = {_fmt(m.get('delta_signed'))}, nodes = {m.get('num_nodes', '–')}, "
                   f"waypoints = {m.get('num_waypoints', '–')}" for name, m in rows.items()]
    lines += [r"\|Δ\| = mean \|#pred − #GT\|; DC-VLN's eval codes Δ signed (mean #pred − #GT), given here:", ""]
    lines += [f"- {n}" for n in count_notes]
    if notes:
        lines += [""] + list(notes)
    if include_published:
        lines += ["", f"Rows marked *{PUBLISHED_NOTE}* are the paper's Table III (val-unseen of the MP3D ground-truth "
                  "graph); they were measured on other scenes and data and are not comparable with ours."]
    return "\n".join(lines) + "\n"
