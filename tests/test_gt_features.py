"""LOAM curvature features: hand cases, a naive loop reference, the analytic curvature of a circle."""

import numpy as np
import pytest

from denserradar.gt.features import extract_features, ring_curvature, rings_from_elevation, voxel_thin
from gt_world import raycast, street_world


def naive_curvature(xyz, ring, k, jump):
    """Per ring, sorted by azimuth, the LOAM formula with explicit neighbour loops."""
    out = np.full(len(xyz), np.nan)
    for r in np.unique(ring):
        idx = np.flatnonzero(ring == r)
        idx = idx[np.argsort(np.arctan2(xyz[idx, 1], xyz[idx, 0]), kind="stable")]
        for pos in range(k, len(idx) - k):
            win = idx[pos - k:pos + k + 1]
            rng = np.linalg.norm(xyz[win], axis=1)
            if np.any(np.abs(np.diff(rng)) > jump):
                continue
            p = xyz[idx[pos]]
            s = sum(xyz[j] - p for j in win if j != idx[pos])
            out[idx[pos]] = np.linalg.norm(s) / (2 * k * np.linalg.norm(p))
    return out


def test_straight_line_is_flat_and_corner_is_sharp():
    # one ring crossing a wall at x = 5 (a straight line in the scan) then a corner turning away
    y = np.linspace(-1.0, 1.0, 21)
    line = np.c_[np.full_like(y, 5.0), y, np.zeros_like(y)]
    curv, valid = ring_curvature(line, np.zeros(21), neighbours=3)
    assert valid.sum() == 21 - 6
    np.testing.assert_allclose(curv[valid], 0.0, atol=1e-6)  # float32 arithmetic
    # corner: wall x = 5 for y < 0, then x = 5 + y for y >= 0 (45° bend at y = 0)
    bent = line.copy()
    bent[y > 0, 0] = 5.0 + y[y > 0]
    curv, valid = ring_curvature(bent, np.zeros(21), neighbours=3)
    corner = int(np.argmin(np.abs(y)))
    assert np.nanargmax(curv) == corner
    assert curv[corner] > 10 * np.nanmedian(curv)


def test_matches_naive_reference_on_a_scan():
    world = street_world(n_frames=1, n_columns=256)
    world.n_rings = 8
    xyz, ring, _ = raycast(world, 0)
    curv, valid = ring_curvature(xyz, ring, neighbours=4, max_range_jump_m=0.8)
    ref = naive_curvature(xyz.astype(np.float64), ring, 4, 0.8)
    np.testing.assert_array_equal(valid, ~np.isnan(ref))
    np.testing.assert_allclose(curv[valid], ref[valid], rtol=1e-3, atol=1e-6)  # float32 vs float64


def test_circle_curvature_matches_the_analytic_value():
    # points on a circle of radius r around the sensor, angular step d: c = d² Σ_{j≤k} j² / k (small d)
    k, d, r = 5, np.deg2rad(0.5), 12.0
    a = np.arange(200) * d
    xyz = np.c_[r * np.cos(a), r * np.sin(a), np.zeros_like(a)]
    curv, valid = ring_curvature(xyz, np.zeros(200), neighbours=k)
    expected = 2 * np.sum(1 - np.cos(np.arange(1, k + 1) * d)) / (2 * k)
    assert expected == pytest.approx(d ** 2 * 55 / (2 * k), rel=1e-3)
    np.testing.assert_allclose(curv[valid], expected, rtol=1e-3)


def test_features_and_helpers():
    world = street_world(n_frames=1, n_columns=512)
    world.n_rings = 16
    xyz, ring, _ = raycast(world, 0)
    f = extract_features(xyz, ring)
    assert len(f.planar) > 200 and len(f.edges) > 5
    assert f.points.shape == (len(f.planar) + len(f.edges), 3)
    # without a ring field the rings come from the elevation angle: the same beams
    derived = rings_from_elevation(xyz, 16)
    assert np.mean(derived == ring) > 0.95
    # thinning keeps one point per voxel
    pts = np.array([[0.01, 0.0, 0.0], [0.02, 0.0, 0.0], [0.5, 0.0, 0.0]])
    np.testing.assert_array_equal(voxel_thin(pts, 0.1), [0, 2])
    np.testing.assert_array_equal(voxel_thin(pts, 0.0), [0, 1, 2])
    with pytest.raises(ValueError):
        extract_features(xyz, ring, planar_curvature_max=0.5, edge_curvature_min=0.1)
