"""Stage helpers: seeds derived from the global seed and a key path."""

from __future__ import annotations

import pytest

from pipeline.stages.common import derived_seed


def test_keys_sharing_a_long_prefix_get_different_seeds() -> None:
    # 9-character ids share their first 8 bytes ("house_00"): each must still get its own seed.
    houses = {derived_seed(2026, "graphs", f"house_{i:03d}") for i in range(30)}
    assert len(houses) == 30
    variants = [derived_seed(2026, "train", v) for v in ("obstacle_gradient", "obstacle_height", "depth")]
    assert len(set(variants)) == 3


def test_key_paths_are_distinct() -> None:
    seeds = [
        derived_seed(7),
        derived_seed(7, 0),
        derived_seed(7, "0"),
        derived_seed(7, "a", "b"),
        derived_seed(7, "ab"),
        derived_seed(7, "b", "a"),
        derived_seed(8, "a", "b"),
        derived_seed(7, 1, 2),
        derived_seed(7, 12),
    ]
    assert len(set(seeds)) == len(seeds)


def test_seed_is_stable_and_32_bit() -> None:
    # Pinned: a change of this value changes every generated scene, graph and training run.
    assert derived_seed(2026, "graphs", "house_003") == derived_seed(2026, "graphs", "house_003")
    assert derived_seed(2026, "graphs", "house_003") == PINNED
    assert all(0 <= derived_seed(s, "k", i) < 2**32 for s in (0, 1, 2**40) for i in range(20))


def test_negative_int_key_is_accepted() -> None:
    assert derived_seed(1, -1) != derived_seed(1, 1)


def test_bad_key_type_is_rejected() -> None:
    with pytest.raises(TypeError, match="key"):
        derived_seed(1, 1.5)  # type: ignore[arg-type]


PINNED = 2245072276
