"""Figures of one node's panorama and obstacle maps (matplotlib, Agg backend).

``plot_polar_grid`` draws any (120, 12) grid as a polar plot: row angle clockwise from the
agent's heading (0 at the top), radius by column (cell d spans [0.25 (d+1), 0.25 (d+2)) m).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.conventions import ANGLE_BIN, DISTANCE_BIN, NUM_ANGLES, NUM_DISTANCES  # noqa: E402
from pipeline.io import atomic_path  # noqa: E402


def plot_polar_grid(ax, grid: np.ndarray, title: str = "", cmap: str = "Greys", vmin: float | None = 0.0, vmax: float | None = None):
    """Draw a (120, 12) grid on a polar ``ax`` (``subplot_kw={"projection": "polar"}``).

    Row i is drawn at i * 3 deg clockwise from the top (the agent's heading); returns the mesh.
    """
    g = np.asarray(grid, dtype=np.float64)
    if g.shape != (NUM_ANGLES, NUM_DISTANCES):
        raise ValueError(f"grid must be (120, 12), got {g.shape}")
    theta = (np.arange(NUM_ANGLES + 1) - 0.5) * ANGLE_BIN  # row edges
    radius = DISTANCE_BIN * (np.arange(NUM_DISTANCES + 1) + 1)
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)  # clockwise
    mesh = ax.pcolormesh(theta, radius, g.T, cmap=cmap, vmin=vmin, vmax=vmax, shading="flat")
    ax.set_ylim(0, radius[-1])
    ax.set_yticks([1.0, 2.0, 3.0])
    ax.tick_params(labelsize=6)
    if title:
        ax.set_title(title, fontsize=8)
    return mesh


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
        ax = fig.add_subplot(grid[rows - 1, j * width:(j + 1) * width], projection="polar")
        plot_polar_grid(ax, m, title=name, vmax=1.0)
    return fig


def save_node_figure(path: str | Path, depth: np.ndarray, rgb: np.ndarray | None, maps: dict[str, np.ndarray], max_depth: float = 10.0) -> None:
    """Write :func:`node_figure` to a PNG atomically."""
    fig = node_figure(depth, rgb, maps, max_depth)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
