"""Top-down episode figures: level panels on a two-storey world, cropping, a written PNG."""

from __future__ import annotations

import numpy as np

from pipeline.viz.trajectory import crop_topdown, episode_extent, episode_levels, plot_episode
from tests.nav_worlds import box_room, stairs_world


def test_levels_touched_by_the_episode():
    nav = stairs_world().nav  # lower floor y = 0, platform y = 1.7 joined by stairs
    lower = np.array([[0.5, 0.0, 1.5], [2.0, 0.0, 1.5]])
    up = np.array([[6.0, 1.7, 1.5], [7.5, 1.7, 1.5]])
    panels = episode_levels(nav, [lower])
    assert len(panels) == 1 and panels[0][1].startswith("level 0")
    panels = episode_levels(nav, [up])
    assert len(panels) == 1 and panels[0][1].startswith("level 1")
    both = episode_levels(nav, [np.concatenate([lower, up])])
    assert [p[1][:7] for p in both] == ["level 0", "level 1"]
    # the level-1 panel holds only floor at platform height
    top1 = both[1][0]
    h = top1["height"][top1["navigable"]]
    assert h.size > 0 and np.all(h > 1.0)


def test_crop_and_extent():
    nav = box_room().nav
    top = nav.topdown()
    ext = episode_extent(top, [np.array([[1.0, 0, 1.0], [2.0, 0, 2.0]])], margin=0.5)
    assert ext == [0.5, 2.5, 0.5, 2.5]
    cut = crop_topdown(top, ext)
    x0, x1, z0, z1 = cut["extent"]
    assert x0 <= 0.5 and x1 >= 2.5 and z0 <= 0.5 and z1 >= 2.5
    assert x1 - x0 < 2.5 and z1 - z0 < 2.5  # at most one cell of slack each side
    assert cut["navigable"].shape == (round((z1 - z0) / nav.cell), round((x1 - x0) / nav.cell))
    # a point outside the scene falls back to the whole scene
    assert episode_extent(top, [np.array([[100.0, 0, 100.0]])], margin=0.1) == [float(v) for v in top["extent"]]


def test_plot_episode_writes_png(tmp_path):
    nav = box_room().nav
    path = np.array([[0.5, 0, 0.5], [1.0, 0, 1.0], [2.0, 0, 2.0]])
    out = tmp_path / "fig.png"
    plot_episode(nav, out, path, path[0], 0.0, np.array([3.0, 0, 3.0]), path, path[[0, -1]], 3.0,
                 title="walk to the sofa", caption="test")
    assert out.read_bytes()[:4] == b"\x89PNG"
    plot_episode(nav.topdown(), tmp_path / "fig2.png", path, path[0], 0.0, path[-1])
    assert (tmp_path / "fig2.png").stat().st_size > 1000
