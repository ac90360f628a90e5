"""Stage ``scenes``: procedural houses (default) or a folder of real meshes -> data/scenes/.

Writes one folder per scene (see pipeline/scenes/mesh.py) and data/scenes/scenes.json.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Literal

from pipeline.io import atomic_path
from pipeline.params import build, section
from pipeline.scenes.index import INDEX_PATH, SCENES_DIR, SceneEntry, assign_splits, write_index
from pipeline.scenes.mesh import save_scene
from pipeline.stages.common import derived_seed, global_seed, print_summary, progress, stage_params, timed


@dataclasses.dataclass(frozen=True)
class RealMeshes:
    """``scenes.meshes``: a folder of real meshes used when ``scenes.source`` is ``meshes``."""

    dir: str = "../shared/data/meshes"
    pattern: str = "*"
    up_axis: str = "z"
    scale: float = 1.0
    splits_by_scene: dict = dataclasses.field(default_factory=dict)

    def validate(self) -> None:
        if self.up_axis not in ("x", "y", "z", "-x", "-y", "-z"):
            raise ValueError(f"up_axis must be one of x, y, z, -x, -y, -z, got {self.up_axis!r}")
        if self.scale <= 0:
            raise ValueError(f"scale must be > 0, got {self.scale}")


@dataclasses.dataclass(frozen=True)
class ScenesConfig:
    source: Literal["procedural", "meshes"] = "procedural"
    count: int = 30
    splits: dict = dataclasses.field(default_factory=lambda: {"train": 0.8, "val_unseen": 0.2})
    procedural: dict = dataclasses.field(default_factory=dict)
    meshes: RealMeshes = RealMeshes()

    def validate(self) -> None:
        if self.count < 1:
            raise ValueError(f"count must be >= 1, got {self.count}")
        if not self.splits or any(not isinstance(v, (int, float)) or v < 0 for v in self.splits.values()):
            raise ValueError(f"splits must map split names to non-negative fractions, got {self.splits}")


def _procedural_scenes(cfg: ScenesConfig, seed: int):
    from pipeline.scenes.procedural import HouseConfig, generate_house

    house_cfg = build(HouseConfig, cfg.procedural, "scenes.procedural")
    for i in range(cfg.count):
        scene_id = f"house_{i:03d}"
        mesh, meta = generate_house(derived_seed(seed, "scenes", i), house_cfg)
        yield scene_id, "procedural", mesh, meta


def _real_scenes(cfg: ScenesConfig):
    from pipeline.scenes.importer import find_mesh_files, import_scene, scene_id_for

    for path in find_mesh_files(cfg.meshes.dir, cfg.meshes.pattern):
        mesh, meta = import_scene(path, cfg.meshes.up_axis, cfg.meshes.scale)
        yield scene_id_for(path), str(path), mesh, meta


def run(cfg: ScenesConfig, seed: int, out_dir: Path = SCENES_DIR) -> list[SceneEntry]:
    """Generate or import every scene into ``out_dir`` (replaced atomically as a whole)."""
    if cfg.source == "procedural":
        items, total = _procedural_scenes(cfg, seed), cfg.count
    else:
        items, total = _real_scenes(cfg), None
    entries: list[SceneEntry] = []
    with atomic_path(out_dir) as tmp:
        tmp.mkdir(parents=True)
        for scene_id, source, mesh, meta in progress(items, "scenes", total):
            save_scene(mesh, tmp / scene_id)
            lo, hi = mesh.bounds()
            extra = {k: v for k, v in meta.items() if k not in ("levels", "has_stairs", "has_ramp", "kind", "num_triangles")}
            entries.append(SceneEntry(
                scene_id=scene_id, split="", source=source,
                mesh_path=str(out_dir / scene_id / "mesh.ply"),
                bounds=[lo, hi], levels=list(meta.get("levels", [])), num_triangles=mesh.num_faces,
                has_stairs=bool(meta.get("has_stairs", False)), has_ramp=bool(meta.get("has_ramp", False)),
                kind=str(meta.get("kind", "house")), extra=_jsonable(extra),
            ))
        ids = [e.scene_id for e in entries]
        if len(set(ids)) != len(ids):
            raise ValueError(f"duplicate scene ids among imported meshes: {sorted(ids)}")
        splits = assign_splits(ids, dict(cfg.splits), derived_seed(seed, "splits"), dict(cfg.meshes.splits_by_scene))
        for e in entries:
            e.split = splits[e.scene_id]
        write_index(entries, tmp / INDEX_PATH.name)
    return entries


def _jsonable(obj):
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def main() -> None:
    params = stage_params()
    cfg = build(ScenesConfig, section(params, "scenes"), "scenes")
    with timed("scenes") as t:
        entries = run(cfg, global_seed(params))
    by_split: dict[str, int] = {}
    for e in entries:
        by_split[e.split] = by_split.get(e.split, 0) + 1
    print_summary("scenes", {
        "source": cfg.source, "scenes": len(entries), "splits": by_split,
        "with stairs": sum(e.has_stairs for e in entries), "with ramps": sum(e.has_ramp for e in entries),
        "triangles (mean)": sum(e.num_triangles for e in entries) / max(len(entries), 1),
        "seconds": t.get("seconds", 0.0),
    })


if __name__ == "__main__":
    main()
