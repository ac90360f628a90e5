"""Statistics of a set of VLN episodes, the same measures for ours and for R2R-CE.

Words are whitespace-separated tokens of the instruction text (R2R-CE val_unseen: mean 26.6);
the vocabulary is the number of distinct lower-case word tokens (punctuation excluded) of
:func:`pipeline.nav.episodes.tokenize`; path nodes are ``reference_path`` points; geodesic is
``info.geodesic_distance`` (metres).
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import numpy as np

from pipeline.nav.episodes import Episode, tokenize


def words(text: str) -> int:
    """Whitespace-separated words of an instruction."""
    return len(text.split())


def _summary(values: Sequence[float]) -> dict[str, float | None]:
    v = np.asarray(values, np.float64)
    if not len(v):  # None, not NaN: the file stays strict JSON
        return {"mean": None, "median": None, "p5": None, "p95": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p5": float(np.percentile(v, 5)),
            "p95": float(np.percentile(v, 95))}


def episode_statistics(episodes: Sequence[Episode], label_free_scenes: Iterable[str] = ()) -> dict[str, Any]:
    """Counts and distributions of a set of episodes (see the module docstring).

    ``share_with_landmarks``: episodes whose instruction names at least one landmark
    (``extra["landmarks"]``; None when the episodes carry no such field, e.g. R2R-CE).
    ``label_free_scenes``: scenes without object labels (their episodes get turn/distance
    instructions only).
    """
    free = set(label_free_scenes)
    scenes = sorted({e.scene_id for e in episodes})
    vocab = {t for e in episodes for t in tokenize(e.instruction) if any(ch.isalnum() for ch in t)}
    has_lm = [bool(e.extra.get("landmarks")) for e in episodes if "landmarks" in e.extra]
    return {
        "episodes": len(episodes),
        "scenes": len(scenes),
        "geodesic_m": _summary([e.geodesic_distance for e in episodes]),
        "path_nodes": _summary([len(e.reference_path) for e in episodes]),
        "words": _summary([words(e.instruction) for e in episodes]),
        "gt_points": _summary([len(e.gt_locations) for e in episodes if e.gt_locations is not None]),
        "vocabulary": len(vocab),
        "share_with_landmarks": float(np.mean(has_lm)) if has_lm else None,
        "label_free_scenes": len(free & set(scenes)),
        "share_label_free_scenes": len(free & set(scenes)) / len(scenes) if scenes else 0.0,
        "label_free_episodes": sum(e.scene_id in free for e in episodes),
    }
