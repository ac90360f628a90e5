"""Episode figures (matplotlib Agg): distributions beside R2R-CE, one example episode top-down."""

from __future__ import annotations

import os
import textwrap
from typing import Any, Mapping, Sequence

import numpy as np

from pipeline.viz.topdown import draw_navigability, new_figure, plt, save_figure, setup_axes
from pipeline.viz.trajectory import draw_episode


def plot_histograms(
    ours: Mapping[str, Sequence[float]], reference: Sequence[float], reference_label: str,
    xlabel: str, path: str | os.PathLike[str], bins: np.ndarray,
) -> None:
    """Density histograms of one measure per split (steps) and of the reference (filled)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.2))
    ax.hist(reference, bins=bins, density=True, color="#bbbbbb", label=f"{reference_label} (n={len(reference)})")
    for split, values in ours.items():
        ax.hist(values, bins=bins, density=True, histtype="step", linewidth=1.6, label=f"ours {split} (n={len(values)})")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def plot_example(nav: Any, episode: Any, path: str | os.PathLike[str]) -> None:
    """Top-down view of one episode: reference nodes, dense gt, start heading, goal radius,
    and the instruction as the title. Axes as in :mod:`pipeline.viz.topdown` (z downward)."""
    td = nav.topdown()
    pts = np.concatenate([episode.reference_path, episode.gt_locations])
    x0, z0 = pts[:, [0, 2]].min(axis=0) - 3.5
    x1, z1 = pts[:, [0, 2]].max(axis=0) + 3.5
    ex = td["extent"]
    extent = [max(x0, ex[0]), min(x1, ex[1]), max(z0, ex[2]), min(z1, ex[3])]
    title = "\n".join(textwrap.wrap(f"{episode.scene_id} #{episode.episode_id}: {episode.instruction}", 80))
    fig, (ax,) = new_figure(td, None, width_in=7.0)
    draw_navigability(ax, td)
    setup_axes(ax, extent, title)
    radius = float(episode.extra.get("goal_radius", 3.0))
    draw_episode(ax, np.zeros((0, 3)), episode.start_position, episode.start_heading, episode.goal_position,
                 reference=episode.gt_locations, reference_nodes=episode.reference_path, success_distance=radius)
    ax.legend(fontsize=7, loc="lower right")
    save_figure(fig, path)
