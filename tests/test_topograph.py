"""GraphUpdate / merging module of the topological graph on hand-made waypoint sets, and its text."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.nav.topograph import MergeConfig, TopoGraph, WorldWaypoint, trajectory_text


def wp(x: float, z: float, score: float = 0.5, y: float = 0.0) -> WorldWaypoint:
    return WorldWaypoint(np.array([x, y, z]), score)


def test_new_waypoints_in_unexplored_space_become_new_nodes():
    g = TopoGraph(np.zeros(3), MergeConfig(0.5, 0.5))
    nb = g.update(0, [wp(2, 0, 0.9), wp(0, 2, 0.8), wp(-2, 0, 0.7)])
    assert nb == [1, 2, 3]
    assert g.nodes[0].visited and not any(g.nodes[i].visited for i in (1, 2, 3))
    # ids in score order (first seen), positions kept
    np.testing.assert_allclose(g.position(1), [2, 0, 0])
    np.testing.assert_allclose(g.position(3), [-2, 0, 0])
    assert g.neighbours(1) == [0]


def test_waypoint_near_existing_node_takes_its_id_and_position():
    g = TopoGraph(np.zeros(3), MergeConfig(0.5, 0.5))
    g.update(0, [wp(2, 0), wp(0, 2)])  # nodes 1 (2,0), 2 (0,2)
    # walk to node 1; from there the predictor sees node 2 again slightly off, and the start
    nb = g.update(1, [wp(0.3, 1.8, 0.9), wp(0.1, -0.2, 0.5), wp(4, 0, 0.4)])
    assert nb == [0, 2, 3]
    np.testing.assert_allclose(g.position(2), [0, 0, 2])  # position of the existing node kept
    assert len(g.nodes) == 4
    assert 1 in g.neighbours(2) and 1 in g.neighbours(0)


def test_two_close_waypoints_merge_keeping_the_higher_score():
    g = TopoGraph(np.zeros(3), MergeConfig(0.5, 0.5))
    nb = g.update(0, [wp(2.0, 0.0, 0.3), wp(2.3, 0.1, 0.9), wp(0.0, 2.0, 0.5)])
    assert len(nb) == 2
    np.testing.assert_allclose(g.position(1), [2.3, 0, 0.1])  # the 0.9 one


def test_thresholds_are_respected_and_height_counts():
    g = TopoGraph(np.zeros(3), MergeConfig(0.5, 0.5))
    g.update(0, [wp(2.0, 0.0, 0.9), wp(2.6, 0.0, 0.8)])  # 0.6 m apart: both kept
    assert len(g.nodes) == 3
    g2 = TopoGraph(np.zeros(3), MergeConfig(0.5, 0.5))
    g2.update(0, [wp(2.0, 0.0, 0.9), wp(2.0, 0.0, 0.8, y=1.0)])  # same xz, another floor
    assert len(g2.nodes) == 3


def test_waypoint_on_the_current_node_is_dropped():
    g = TopoGraph(np.zeros(3))
    assert g.update(0, [wp(0.2, 0.1), wp(2, 0)]) == [1]
    assert 0 not in g.neighbours(0)


def test_revisit_reuses_stored_neighbours_and_generates_nothing():
    g = TopoGraph(np.zeros(3))
    first = g.update(0, [wp(2, 0), wp(0, 2)])
    g.update(1, [wp(4, 0)])
    n_nodes = len(g.nodes)
    assert not g.needs_waypoints(0)
    again = g.update(0, [wp(-3, 0), wp(0, -3)])  # ignored at a visited node
    assert again == first == [1, 2]
    assert len(g.nodes) == n_nodes
    assert g.update(0, None) == [1, 2]


def test_path_plans_over_edges_for_backtracking():
    g = TopoGraph(np.zeros(3))
    g.update(0, [wp(2, 0), wp(0, 2)])  # 1, 2
    g.update(1, [wp(4, 0)])  # 3
    g.update(3, [wp(6, 0)])  # 4
    # from node 4, going to the unvisited node 2 means backtracking 3 -> 1 -> 0 first
    assert g.path(4, 2) == [4, 3, 1, 0, 2]
    assert g.path(3, 3) == [3]
    g.add_node(np.array([10.0, 0, 10.0]))
    assert g.path(0, 5) == []
    with pytest.raises(KeyError):
        g.path(0, 99)


def test_path_is_shortest_by_edge_length():
    g = TopoGraph(np.zeros(3), MergeConfig(0.3, 0.3))
    g.update(0, [wp(1, 0), wp(0, 3)])  # 1 (1,0), 2 (0,3)
    g.update(1, [wp(1, 3)])  # 3 (1,3)
    g.update(2, [wp(1, 3.1)])  # merges with 3: 0-2-3 is 3 + 1 = 4 m, 0-1-3 is 1 + 3 = 4 m
    g.update(3, [wp(1.0, 1.5)])  # 4 (1,1.5) on the way
    g.update(4, [wp(1.0, 0.1)])  # merges with 1
    assert g.path(0, 3) in ([0, 1, 4, 3], [0, 1, 3])
    assert g.path(0, 4) == [0, 1, 4]


def test_text_formats():
    g = TopoGraph(np.zeros(3))
    g.update(0, [wp(2, 0, 0.9), wp(0, 2, 0.8), wp(-2, 0, 0.7)])  # 1, 2, 3
    g.update(2, [wp(0, 4)])  # 4
    assert g.topo_text() == "Place 0 is connected with Places 1, 2, 3\nPlace 2 is connected with Places 0, 4"
    assert g.visit_info_text([4, 0]) == "Place 4 (unvisited), Place 0 (visited)"
    assert trajectory_text([0, 2]) == "Place 0 2"
    assert g.supplementary_ids(2, [0, 4]) == [1, 3]
    assert g.supplementary_text(2, [0, 4]) == (
        "Place 1, which is corresponding to Image 1\nPlace 3, which is corresponding to Image 3")
    assert g.supplementary_text(2, [0, 4], {1: 7}) == "Place 1, which is corresponding to Image 7\nPlace 3"
    assert g.supplementary_text(2, [0, 1, 3, 4]) == "Nothing yet."
    g.update(4, [wp(0, 2.1)])
    assert g.topo_text().splitlines()[-1] == "Place 4 is connected with Place 2"
