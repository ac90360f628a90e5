"""Stage ``obstacle_maps``: gradient and fixed-height obstacle maps from every panorama ->
data/obstacle_maps/<scene>.npz (node_ids, gradient (N,120,12), height (N,120,12), uint8; with
``obstacle_maps.far_context`` also far_context (N,120,4) float32, :mod:`pipeline.far_context`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.conventions import FAR_CONTEXT_CHANNELS, pinhole_intrinsics
from pipeline.far_context import far_context
from pipeline.io import atomic_path, savez_atomic
from pipeline.obstacle_map import ObstacleConfig, obstacle_maps
from pipeline.panorama_store import PanoramaReader
from pipeline.params import build, embodiment, section
from pipeline.stages.common import print_summary, progress, stage_params, timed

PANORAMA_DIR = Path("data/panoramas")
OBSTACLE_DIR = Path("data/obstacle_maps")


def obstacle_path(scene_id: str, root: Path = OBSTACLE_DIR) -> Path:
    return root / f"{scene_id}.npz"


def read_obstacle_maps(scene_id: str, root: Path = OBSTACLE_DIR) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{node_id: (gradient map, fixed-height map)} of one scene."""
    from pipeline.io import InputError

    path = obstacle_path(scene_id, root)
    if not path.is_file():
        raise InputError(f"obstacle maps not found: {path}")
    data = np.load(path, allow_pickle=False)
    return {str(n): (g, h) for n, g, h in zip(data["node_ids"], data["gradient"], data["height"])}


def read_far_context(scene_id: str, root: Path = OBSTACLE_DIR) -> dict[str, np.ndarray] | None:
    """{node_id: far context (120, 4) float32} of one scene, or None when the maps were built
    without ``obstacle_maps.far_context``."""
    from pipeline.io import InputError

    path = obstacle_path(scene_id, root)
    if not path.is_file():
        raise InputError(f"obstacle maps not found: {path}")
    data = np.load(path, allow_pickle=False)
    if "far_context" not in data.files:
        return None
    return {str(n): c for n, c in zip(data["node_ids"], data["far_context"])}


def main() -> None:
    params = stage_params()
    cfg = build(ObstacleConfig, section(params, "obstacle_maps"), "obstacle_maps")
    body = embodiment(params)
    k = pinhole_intrinsics(body.depth_width, body.depth_height, body.hfov)
    files = sorted(PANORAMA_DIR.glob("*.arrow"))
    total_nodes, obstacle_frac = 0, []
    with timed("obstacle_maps") as t, atomic_path(OBSTACLE_DIR) as tmp:
        tmp.mkdir(parents=True)
        for f in progress(files, "obstacle maps", len(files)):
            with PanoramaReader(f) as reader:
                grads, heights, far = [], [], []
                for i in range(len(reader)):
                    depth = reader.depth(i)
                    g, h = obstacle_maps(depth, k, body.camera_height, cfg)
                    grads.append(g)
                    heights.append(h)
                    if cfg.far_context:
                        far.append(far_context(depth, k, body.camera_height, cfg))
                ids = np.asarray(reader.node_ids, dtype=str)
                scene_id = reader.scene_id
            grad = np.stack(grads) if grads else np.zeros((0, 120, 12), np.uint8)
            hgt = np.stack(heights) if heights else np.zeros((0, 120, 12), np.uint8)
            extra = {}
            if cfg.far_context:
                extra["far_context"] = np.stack(far) if far else np.zeros((0, 120, FAR_CONTEXT_CHANNELS), np.float32)
            savez_atomic(obstacle_path(scene_id, tmp), node_ids=ids, gradient=grad, height=hgt, **extra)
            total_nodes += len(ids)
            if len(ids):
                obstacle_frac.append((grad.mean(), hgt.mean()))
    fr = np.mean(obstacle_frac, axis=0) if obstacle_frac else (0.0, 0.0)
    print_summary("obstacle_maps", {"scenes": len(files), "nodes": total_nodes,
                                    "obstacle cells, gradient map": float(fr[0]),
                                    "obstacle cells, fixed-height map": float(fr[1]), "seconds": t["seconds"]})


if __name__ == "__main__":
    main()
