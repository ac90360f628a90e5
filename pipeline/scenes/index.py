"""The scene index ``data/scenes/scenes.json``: which scenes exist, their split and source."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.io import InputError, read_json, write_json

INDEX_VERSION = 1
SCENES_DIR = Path("data/scenes")
INDEX_PATH = SCENES_DIR / "scenes.json"
SPLITS = ("train", "val_seen", "val_unseen", "holdout")  # holdout: real meshes no predictor trains on


@dataclasses.dataclass
class SceneEntry:
    """One scene: id, split, where it came from, and where its mesh folder is (repo-relative)."""

    scene_id: str
    split: str
    source: str
    mesh_path: str
    bounds: list[list[float]]
    levels: list[float]
    num_triangles: int
    has_stairs: bool = False
    has_ramp: bool = False
    kind: str = "house"
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def folder(self) -> Path:
        return Path(self.mesh_path).parent


def write_index(entries: list[SceneEntry], path: str | Path = INDEX_PATH) -> None:
    write_json(path, {"version": INDEX_VERSION, "scenes": [dataclasses.asdict(e) for e in entries]})


def read_index(path: str | Path = INDEX_PATH) -> list[SceneEntry]:
    """Read and validate the scene index; problems raise InputError naming the file and field."""
    data = read_json(path, "scene index")
    if not isinstance(data, dict) or data.get("version") != INDEX_VERSION or not isinstance(data.get("scenes"), list):
        raise InputError(f"scene index {path}: expected {{'version': {INDEX_VERSION}, 'scenes': [...]}}")
    fields = {f.name for f in dataclasses.fields(SceneEntry)}
    required = {f.name for f in dataclasses.fields(SceneEntry) if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    out = []
    for i, item in enumerate(data["scenes"]):
        if not isinstance(item, dict) or not required <= set(item):
            missing = sorted(required - set(item)) if isinstance(item, dict) else sorted(required)
            raise InputError(f"scene index {path}: scenes[{i}] is missing {missing}")
        entry = SceneEntry(**{k: v for k, v in item.items() if k in fields})
        if entry.split not in SPLITS:
            raise InputError(f"scene index {path}: scenes[{i}].split must be one of {SPLITS}, got {entry.split!r}")
        out.append(entry)
    return out


def scenes_by_split(entries: list[SceneEntry]) -> dict[str, list[SceneEntry]]:
    """Entries grouped by split, in index order (splits with no scene are absent)."""
    out: dict[str, list[SceneEntry]] = {}
    for e in entries:
        out.setdefault(e.split, []).append(e)
    return out


def assign_splits(scene_ids: list[str], fractions: dict[str, float], seed: int,
                  fixed: dict[str, str] | None = None) -> dict[str, str]:
    """Disjoint split per scene: ``fixed`` names some scenes' splits; the rest are shuffled with
    ``seed`` and cut by ``fractions`` (normalised; every split with a positive fraction gets at
    least one scene when there are enough scenes)."""
    fixed = dict(fixed or {})
    for sid, split in fixed.items():
        if split not in SPLITS:
            raise ValueError(f"split for scene {sid!r} must be one of {SPLITS}, got {split!r}")
    rest = [s for s in scene_ids if s not in fixed]
    names = [k for k, v in fractions.items() if v > 0]
    if any(k not in SPLITS for k in fractions):
        raise ValueError(f"split names must be among {SPLITS}, got {sorted(fractions)}")
    if rest and not names:
        raise ValueError("no split has a positive fraction")
    order = np.random.default_rng(seed).permutation(len(rest))
    total = sum(fractions[k] for k in names)
    counts = [int(round(fractions[k] / total * len(rest))) for k in names]
    if len(rest) >= len(names):
        for i in range(len(names)):
            if counts[i] == 0:
                counts[int(np.argmax(counts))] -= 1
                counts[i] = 1
    counts[0] += len(rest) - sum(counts)  # rounding remainder goes to the first split
    out = dict(fixed)
    start = 0
    for name, n in zip(names, counts):
        for k in order[start:start + n]:
            out[rest[k]] = name
        start += n
    return {s: out[s] for s in scene_ids}
