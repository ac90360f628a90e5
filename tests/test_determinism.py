"""Pinned behaviour of the data half on one small procedural house: the navigability model and
its generated graph hash to fixed values (issue 9: a fresh clone on another machine gave other
graphs). Heights are hashed on the model's 0.1 mm grid, so only a change of behaviour (or of
the scene generator) moves them; when a change is intended, update the pins in the same commit
and say why. Machine noise in the ray caster's last bits is absorbed by the quantisation
(pipeline/navigability.py) and must not move them."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from pipeline.graph import GraphConfig, generate_graph, graph_to_dict
from pipeline.navigability import QUANTUM, NavConfig, NavigabilityModel
from pipeline.scenes.procedural import HouseConfig, generate_house
from pipeline.stages.common import derived_seed

HOUSE = HouseConfig(area_range=(40.0, 60.0), rooms_range=(3, 4))
SEED = 11
PINNED = {
    "navigable_cells": 32290,
    "navigability_sha256": "2b22ea945fd16ebde6c96ffb0968f172b3365533c2be8bdb6a7c5b0d7d907126",
    "graph_nodes": 34,
    "graph_sha256": "e12f4d1a6e6ddb0e46714a8ecf4cf2ac2f48edc32fbf6657a004af9a196d3a2e",
}


def navigability_digest(nav: NavigabilityModel) -> str:
    """SHA-256 of the model's decisions: heights on the 0.1 mm grid (NaN -> a sentinel), the
    navigable mask and the component labels, with the grid origin and shape."""
    h = np.where(np.isnan(nav.heights), np.iinfo(np.int64).min, np.rint(np.nan_to_num(nav.heights) / QUANTUM)).astype(np.int64)
    d = hashlib.sha256()
    d.update(json.dumps({"shape": list(nav.heights.shape), "origin": [round(v / QUANTUM) for v in nav.origin]}).encode())
    for a in (h, nav.navigable.astype(np.uint8), nav.component.astype(np.int32)):
        d.update(np.ascontiguousarray(a).tobytes())
    return d.hexdigest()


def graph_digest(graph) -> str:
    """SHA-256 of the graph as the pipeline writes it (DC-VLN JSON, sorted keys)."""
    return hashlib.sha256(json.dumps(graph_to_dict(graph), sort_keys=True).encode()).hexdigest()


@pytest.fixture(scope="module")
def built():
    mesh, _ = generate_house(SEED, HOUSE)
    nav = NavigabilityModel.build(mesh, NavConfig(require_ceiling=True))
    graph = generate_graph(nav, GraphConfig(), np.random.default_rng(derived_seed(2026, "graphs", "pinned")))
    return nav, graph


def test_pinned_navigability_and_graph(built) -> None:
    nav, graph = built
    got = {"navigable_cells": int(nav.navigable.sum()), "navigability_sha256": navigability_digest(nav),
           "graph_nodes": graph.num_nodes, "graph_sha256": graph_digest(graph)}
    assert got == PINNED


def test_rebuild_is_identical(built) -> None:
    """A second build in the same process (Embree's threads in another order) is identical."""
    nav, _ = built
    again = NavigabilityModel.build(generate_house(SEED, HOUSE)[0], NavConfig(require_ceiling=True), nthreads=1)
    assert navigability_digest(again) == navigability_digest(nav)
    assert np.array_equal(again.heights, nav.heights, equal_nan=True)


def test_heights_lie_on_the_quantum_grid(built) -> None:
    nav, _ = built
    h = nav.heights[~np.isnan(nav.heights)].astype(np.float64)
    assert np.abs(h / QUANTUM - np.rint(h / QUANTUM)).max() < 0.01  # float32 storage of k * 0.1 mm
