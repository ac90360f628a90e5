"""The geometric conventions: heading direction, polar grid bins and round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline import conventions as C


def test_heading_directions_follow_dcvln():
    # heading 0 looks along +z; clockwise seen from above: 90 deg -> -x, 270 deg -> +x.
    np.testing.assert_allclose(C.heading_to_direction(0.0), [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(C.heading_to_direction(math.pi / 2), [-1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(C.heading_to_direction(math.pi), [0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(C.heading_to_direction(3 * math.pi / 2), [1.0, 0.0], atol=1e-12)


def test_direction_heading_round_trip():
    h = np.linspace(0, 2 * math.pi, 721)[:-1]
    d = C.heading_to_direction(h)
    np.testing.assert_allclose(C.direction_to_heading(d[:, 0], d[:, 1]), h, atol=1e-9)


def test_dcvln_edge_angle_formula_matches():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(200, 2))
    ours = C.direction_to_heading(v[:, 0], v[:, 1])
    theirs = np.arctan2(v[:, 1], v[:, 0]) - math.pi / 2
    theirs = np.where(theirs < 0, theirs + 2 * math.pi, theirs)
    np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_angle_index_nearest_bin_and_wrap():
    deg = math.radians
    assert C.angle_index(deg(0.0)) == 0
    assert C.angle_index(deg(1.49)) == 0
    assert C.angle_index(deg(1.5)) == 1
    assert C.angle_index(deg(358.6)) == 0  # nearest bin wraps to row 0
    assert C.angle_index(deg(-3.0)) == 119
    assert C.angle_index(deg(90.0)) == 30


@pytest.mark.parametrize(
    "dist,col", [(0.24, -1), (0.25, 0), (0.49, 0), (0.5, 1), (3.0, 11), (3.2499, 11), (3.25, -1), (10.0, -1)]
)
def test_distance_index_bin_edges(dist, col):
    assert int(C.distance_index(dist)) == col


@pytest.mark.parametrize("src", [(0.0, 0.0), (1.5, -2.0), (-37.3, 112.9), (1234.5, -987.6)])
def test_cell_round_trip_all_cells(src):
    # A decoded cell sits exactly on its bin's lower edge; mapping it back must give the same
    # cell for all 1440 cells (the topological graph maps waypoints back and forth).
    rows, cols = np.meshgrid(np.arange(C.NUM_ANGLES), np.arange(C.NUM_DISTANCES), indexing="ij")
    src = np.asarray(src)
    for heading in (0.0, 0.7, math.pi / 2, math.pi, 4.1, 5.9, 2 * math.pi - 1e-9):
        xz = C.cell_to_world(src, heading, rows, cols)
        r, c = C.world_to_cell(src, heading, xz)
        np.testing.assert_array_equal(r, rows)
        np.testing.assert_array_equal(c, cols)


def test_distance_index_lower_edge_tolerance():
    # Points a hair below a lower edge (float error of a decoded point) are in the bin ...
    for d in range(C.NUM_DISTANCES):
        edge = C.column_distance(d)
        assert int(C.distance_index(edge * (1 - 1e-15))) == d
        assert int(C.distance_index(edge - 0.5 * C.EDGE_TOLERANCE)) == d
        # ... but a real gap below the edge is not.
        assert int(C.distance_index(edge - 1e-4)) == d - 1
    assert int(C.distance_index(C.MAX_RANGE - 0.5 * C.EDGE_TOLERANCE)) == -1


def test_polar_world_round_trip_random():
    rng = np.random.default_rng(1)
    src = rng.normal(size=2)
    heading = 2.3
    ang = rng.uniform(0, 2 * math.pi, 500)
    dist = rng.uniform(0.01, 5.0, 500)
    xz = C.polar_to_world(src, heading, ang, dist)
    a2, d2 = C.world_to_polar(src, heading, xz)
    np.testing.assert_allclose(d2, dist, atol=1e-9)
    np.testing.assert_allclose(np.cos(a2 - ang), 1.0, atol=1e-9)


def test_relative_angle_is_clockwise_from_heading():
    # Agent at origin looking along -x (heading 90 deg): its right is -z (clockwise 90 deg,
    # row 30) and its left +z (row 90).
    r, c = C.world_to_cell(np.zeros(2), math.pi / 2, np.array([[0.0, -1.0], [0.0, 1.0]]))
    assert r.tolist() == [30, 90] and c.tolist() == [3, 3]


def test_view_headings_clockwise():
    np.testing.assert_allclose(np.degrees(C.view_headings(0.0)), np.arange(12) * 30.0, atol=1e-9)
    assert C.ROWS_PER_VIEW * C.NUM_VIEWS == C.NUM_ANGLES


def test_camera_extrinsic_maps_forward_to_plus_z():
    pos = np.array([1.0, 1.25, 2.0])
    for h in (0.0, 1.0, 4.0):
        ext = C.world_to_camera_extrinsic(pos, h)
        fwd = np.r_[C.heading_to_direction3(h), 0.0]
        right = np.r_[C.heading_to_direction3(h + math.pi / 2), 0.0]
        np.testing.assert_allclose(ext @ np.r_[pos, 1.0], [0, 0, 0, 1], atol=1e-12)
        np.testing.assert_allclose((ext @ fwd)[:3], [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose((ext @ right)[:3], [1, 0, 0], atol=1e-12)  # image x to the right
        np.testing.assert_allclose((ext @ np.array([0, 1.0, 0, 0]))[:3], [0, -1, 0], atol=1e-12)  # image y down
        assert np.isclose(np.linalg.det(ext[:3, :3]), 1.0)


def test_intrinsics_hfov():
    k = C.pinhole_intrinsics(256, 256, 90.0)
    assert k[0, 0] == pytest.approx(128.0)
    assert k[0, 2] == 128.0 and k[1, 2] == 128.0
