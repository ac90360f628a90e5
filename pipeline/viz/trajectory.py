"""Top-down figures of one navigation episode: floor, agent path, reference path, start, goal, success radius.

Same axes as :mod:`pipeline.viz.topdown` (world x right, z downward, metres), cropped to the
episode with a margin. Layers: the navigable floor of ``NavigabilityModel.topdown()`` (height
shaded), the dense reference path (gt ``locations``, dashed), the sparse reference nodes, the
agent's low-level positions, the start (with its heading arrow), the goal and its success circle.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from pipeline.conventions import heading_to_direction
from pipeline.viz.topdown import (detect_levels, draw_navigability, draw_polyline, level_bands, level_topdown, new_figure,
                                  save_figure, setup_axes)

AGENT_COLOR = "#d62728"
REFERENCE_COLOR = "#1f77b4"
GOAL_COLOR = "#2ca02c"
START_COLOR = "#ff7f0e"
CROP_MARGIN = 2.0  # m around the episode's points (and at least the success circle)


def episode_extent(topdown: dict, points: list[np.ndarray], margin: float = CROP_MARGIN) -> list[float]:
    """[x0, x1, z0, z1] around ``points`` (arrays of (N, 3)) plus ``margin``, inside the scene extent."""
    pts = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points if p is not None])
    sx0, sx1, sz0, sz1 = (float(v) for v in topdown["extent"])
    x0, x1 = max(sx0, pts[:, 0].min() - margin), min(sx1, pts[:, 0].max() + margin)
    z0, z1 = max(sz0, pts[:, 2].min() - margin), min(sz1, pts[:, 2].max() + margin)
    if x1 <= x0 or z1 <= z0:  # points outside the scene extent: fall back to the whole scene
        return [sx0, sx1, sz0, sz1]
    return [x0, x1, z0, z1]


def crop_topdown(topdown: dict, extent: list[float]) -> dict:
    """``topdown`` arrays cut to the cells covering ``extent`` = [x0, x1, z0, z1] (fewer pixels to draw)."""
    sx0, sx1, sz0, sz1 = (float(v) for v in topdown["extent"])
    h, w = np.asarray(topdown["navigable"]).shape
    cx, cz = (sx1 - sx0) / w, (sz1 - sz0) / h
    c0 = int(np.clip(np.floor((extent[0] - sx0) / cx), 0, w - 1))
    c1 = int(np.clip(np.ceil((extent[1] - sx0) / cx), c0 + 1, w))
    r0 = int(np.clip(np.floor((extent[2] - sz0) / cz), 0, h - 1))
    r1 = int(np.clip(np.ceil((extent[3] - sz0) / cz), r0 + 1, h))
    out = {k: np.asarray(v)[r0:r1, c0:c1] for k, v in topdown.items() if k != "extent"}
    out["extent"] = [sx0 + c0 * cx, sx0 + c1 * cx, sz0 + r0 * cz, sz0 + r1 * cz]
    return out


def draw_episode(
    ax: Any,
    positions: np.ndarray,
    start: np.ndarray,
    start_heading: float,
    goal: np.ndarray,
    reference: np.ndarray | None = None,
    reference_nodes: np.ndarray | None = None,
    success_distance: float = 3.0,
) -> None:
    """Add the episode layers (paths, start, goal, success circle) to an axes in (x, z)."""
    import matplotlib.patches as mpatches

    g = np.asarray(goal, dtype=np.float64).reshape(3)
    ax.add_patch(mpatches.Circle((g[0], g[2]), success_distance, fill=True, facecolor=GOAL_COLOR, alpha=0.12,
                                 edgecolor=GOAL_COLOR, linewidth=1.2, linestyle="-", zorder=2,
                                 label=f"success radius {success_distance:g} m"))
    if reference is not None and len(reference):
        draw_polyline(ax, reference, color=REFERENCE_COLOR, linewidth=1.6, zorder=4, linestyle="--",
                      label="reference path (gt)")
    if reference_nodes is not None and len(reference_nodes):
        r = np.asarray(reference_nodes, dtype=np.float64).reshape(-1, 3)
        ax.scatter(r[:, 0], r[:, 2], s=14, c=REFERENCE_COLOR, edgecolors="white", linewidths=0.4, zorder=5)
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    draw_polyline(ax, p, color=AGENT_COLOR, linewidth=1.6, zorder=6, label="agent path")
    if len(p):
        ax.scatter([p[-1, 0]], [p[-1, 2]], s=30, marker="X", c=AGENT_COLOR, edgecolors="white", linewidths=0.5,
                   zorder=7, label="agent end")
    s = np.asarray(start, dtype=np.float64).reshape(3)
    dx, dz = heading_to_direction(start_heading)
    ax.scatter([s[0]], [s[2]], s=40, marker="o", c=START_COLOR, edgecolors="black", linewidths=0.5, zorder=8,
               label="start")
    ax.annotate("", xy=(s[0] + 0.8 * dx, s[2] + 0.8 * dz), xytext=(s[0], s[2]),
                arrowprops=dict(arrowstyle="->", color=START_COLOR, lw=1.5), zorder=8)
    ax.scatter([g[0]], [g[2]], s=80, marker="*", c=GOAL_COLOR, edgecolors="black", linewidths=0.5, zorder=8,
               label="goal")


def episode_levels(nav: Any, points: list[np.ndarray]) -> list[tuple[dict, str]]:
    """(topdown, label) per floor level the episode's points touch, for a multi-level ``nav``.

    Levels and bands come from :mod:`pipeline.viz.topdown` (``detect_levels``/``level_bands``);
    a single-level scene gives one panel with the plain ``nav.topdown()``.
    """
    top = nav.topdown()
    floor = nav.navigable_points()
    cell = float(nav.config.cell_size)
    levels = detect_levels(floor, cell_area_m2=cell * cell)
    if len(levels) < 2:
        return [(top, "")]
    ys = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 3)[:, 1] for p in points if p is not None])
    out = []
    for k, band in enumerate(level_bands(levels)):
        if np.any((ys >= band[0]) & (ys < band[1])):
            out.append((level_topdown(top, floor, band, cell), f"level {k} (floor y = {levels[k]:.2f} m)"))
    return out or [(top, "")]


def plot_episode(
    topdown: dict | Any,
    path: str | os.PathLike[str],
    positions: np.ndarray,
    start: np.ndarray,
    start_heading: float,
    goal: np.ndarray,
    reference: np.ndarray | None = None,
    reference_nodes: np.ndarray | None = None,
    success_distance: float = 3.0,
    title: str = "",
    caption: str = "",
) -> None:
    """One PNG of an episode, written atomically.

    ``topdown``: ``NavigabilityModel.topdown()`` (one panel), or the ``NavigabilityModel`` itself:
    then one panel per floor level the episode touches (the whole path drawn on each), so the
    floor of another storey does not hide this one's walls.
    """
    g = np.asarray(goal, dtype=np.float64).reshape(1, 3)
    circle = np.array([[g[0, 0] - success_distance, g[0, 1], g[0, 2] - success_distance],
                       [g[0, 0] + success_distance, g[0, 1], g[0, 2] + success_distance]])
    pts = [positions, np.asarray(start).reshape(1, 3), g, reference]
    panels = [(topdown, "")] if isinstance(topdown, dict) else episode_levels(topdown, pts)
    extent = episode_extent(panels[0][0], pts + [circle])
    fig, axes = new_figure({**panels[0][0], "extent": extent}, title or None, width_in=6.0, panels=len(panels))
    for ax, (top, label) in zip(axes, panels):
        draw_navigability(ax, crop_topdown(top, extent))
        draw_episode(ax, positions, start, start_heading, goal, reference, reference_nodes, success_distance)
        setup_axes(ax, extent, " | ".join(t for t in (label, caption) if t) or None)
    axes[-1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, framealpha=0.9)
    save_figure(fig, path, dpi=100)
