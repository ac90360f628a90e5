"""The data-scale benchmark's subsets: whole houses, nested, seeded, never larger than the table."""

from __future__ import annotations

import pytest

from benchmarks.bench_data_scale import nested_scene_subsets


def test_subsets_are_nested_seeded_and_bounded() -> None:
    ids = [f"house_{i:03d}" for i in range(24)] * 3  # one id per node row
    a = nested_scene_subsets(ids, [6, 12, 24], seed=7)
    assert [len(a[n]) for n in (6, 12, 24)] == [6, 12, 24]
    assert set(a[6]) < set(a[12]) < set(a[24]) == set(ids)
    assert a == nested_scene_subsets(ids, [24, 12, 6], seed=7)
    assert a[6] != nested_scene_subsets(ids, [6], seed=8)[6]
    with pytest.raises(SystemExit, match="24 houses"):
        nested_scene_subsets(ids, [48], seed=7)
