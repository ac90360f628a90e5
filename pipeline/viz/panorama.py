"""Figures of one node's panorama and obstacle maps (matplotlib, Agg backend).

The polar maps are drawn by :func:`pipeline.viz.heatmap.plot_polar_grid` (row angle clockwise
from the agent's heading, 0 at the top; radius by column).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.io import atomic_path  # noqa: E402
from pipeline.viz.heatmap import plot_polar_grid, polar_axes  # noqa: E402


def plot_view_strip(axes, views: np.ndarray, depth: bool = True, max_depth: float = 10.0) -> None:
    """Show 12 views on 12 axes: depth (12, H, W) metres (0 = no hit drawn black) or RGB (12, h, w, 3)."""
    for k, ax in enumerate(axes):
        if depth:
            ax.imshow(views[k], cmap="viridis", vmin=0.0, vmax=max_depth)
        else:
            ax.imshow(views[k])
        ax.set_title(f"{30 * k} deg", fontsize=6)
        ax.axis("off")


def node_figure(depth: np.ndarray, rgb: np.ndarray | None, maps: dict[str, np.ndarray], max_depth: float = 10.0):
    """Figure: depth strip, RGB strip (if any) and one polar plot per named (120, 12) map."""
    rows = 2 + (rgb is not None)
    fig = plt.figure(figsize=(14, 2.2 * rows + 1.5))
    grid = fig.add_gridspec(rows, 12, height_ratios=[1] * (rows - 1) + [2.2])
    plot_view_strip([fig.add_subplot(grid[0, k]) for k in range(12)], depth, True, max_depth)
    if rgb is not None:
        plot_view_strip([fig.add_subplot(grid[1, k]) for k in range(12)], rgb, False)
    n = max(len(maps), 1)
    width = 12 // n
    for j, (name, m) in enumerate(maps.items()):
        ax = polar_axes(fig, grid[rows - 1, j * width:(j + 1) * width])
        plot_polar_grid(ax, m, name, "Greys", 0.0, 1.0)
    return fig


def save_node_figure(path: str | Path, depth: np.ndarray, rgb: np.ndarray | None, maps: dict[str, np.ndarray], max_depth: float = 10.0) -> None:
    """Write :func:`node_figure` to a PNG atomically."""
    fig = node_figure(depth, rgb, maps, max_depth)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
