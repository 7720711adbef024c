"""Ground removal: plane fits (hand cases, naive RANSAC reference), ground F1 on a street scene."""

import numpy as np
import pytest

from denserradar.gt.ground import GroundRemover, fit_plane_lsq, ransac_ground, ransac_plane
from gt_world import raycast, street_world


def naive_ransac_scores(xyz, iterations, distance_m, max_tilt_deg, sample_points, seed):
    """Loop version of the hypothesis scoring (same random draws)."""
    rng = np.random.default_rng(seed)
    tri_idx = rng.integers(0, len(xyz), size=(iterations, 3))
    subset = xyz if len(xyz) <= sample_points else xyz[rng.choice(len(xyz), sample_points, replace=False)]
    best, best_score = None, -1
    for a, b, c in tri_idx:
        n = np.cross(xyz[b] - xyz[a], xyz[c] - xyz[a]).astype(np.float64)
        if np.linalg.norm(n) <= 1e-9:
            continue
        n /= np.linalg.norm(n)
        n = -n if n[2] < 0 else n
        if n[2] < np.cos(np.deg2rad(max_tilt_deg)):
            continue
        d = -n @ xyz[a]
        score = sum(abs(p @ n + d) <= distance_m for p in subset)
        if score > best_score:
            best, best_score = (n, d), score
    return best


def test_plane_through_three_points_and_lsq():
    pts = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    plane = fit_plane_lsq(pts)
    np.testing.assert_allclose(plane.normal, [0, 0, 1], atol=1e-12)
    assert plane.offset == pytest.approx(-1.0)
    np.testing.assert_allclose(plane.signed_distance(np.array([[5.0, 5.0, 3.0]])), [2.0], atol=1e-6)
    with pytest.raises(ValueError):
        fit_plane_lsq(pts[:2])


def test_ransac_matches_naive_reference_before_refinement():
    rng = np.random.default_rng(3)
    ground = np.c_[rng.uniform(-20, 20, (300, 2)), rng.normal(-1.8, 0.02, 300)]
    wall = np.c_[rng.uniform(-20, 20, 400), np.full(400, 6.0), rng.uniform(-1.8, 4.0, 400)]
    xyz = np.vstack([ground, wall]).astype(np.float32)
    n_ref, d_ref = naive_ransac_scores(xyz, 40, 0.1, 20.0, 500, 5)
    plane, inliers = ransac_plane(xyz, distance_m=0.1, iterations=40, max_tilt_deg=20.0, sample_points=500, seed=5)
    # refinement moves the plane a little; the chosen hypothesis (the ground, not the bigger wall) agrees
    assert np.degrees(np.arccos(min(1.0, abs(plane.normal @ n_ref)))) < 2.0
    assert abs(plane.offset - d_ref) < 0.1
    assert 280 <= inliers <= 320


def test_tilt_constraint_rejects_the_bigger_wall():
    rng = np.random.default_rng(4)
    ground = np.c_[rng.uniform(-20, 20, (200, 2)), rng.normal(-1.8, 0.02, 200)]
    wall = np.c_[rng.uniform(-20, 20, 800), np.full(800, 6.0), rng.uniform(-1.8, 4.0, 800)]
    xyz = np.vstack([ground, wall]).astype(np.float32)
    free, _ = ransac_plane(xyz, distance_m=0.1, iterations=300, max_tilt_deg=90.0, seed=0)
    upright, _ = ransac_plane(xyz, distance_m=0.1, iterations=300, max_tilt_deg=10.0, seed=0)
    assert abs(free.normal[2]) < 0.1  # unconstrained RANSAC takes the wall
    assert upright.normal[2] > 0.99 and upright.offset == pytest.approx(1.8, abs=0.05)


@pytest.fixture(scope="module")
def street_scan():
    world = street_world(n_frames=1, n_columns=512)
    world.n_rings = 32
    xyz, _, hit = raycast(world, 0)
    return xyz.astype(np.float32), hit == -1


def _f1(pred, truth):
    tp = np.sum(pred & truth)
    return 2 * tp / (pred.sum() + truth.sum())


def test_ransac_ground_on_street_scene(street_scan):
    xyz, truth = street_scan
    assert truth.mean() < 0.6  # walls and objects are a large part of the scan
    mask, plane = ransac_ground(xyz)
    # every ground return is found; the misses are wall and box bottoms within distance_m of the ground
    assert np.all(mask[truth])
    assert _f1(mask, truth) > 0.975
    assert plane.normal[2] > 0.999 and plane.offset == pytest.approx(1.8, abs=0.05)


def test_patchwork_ground_on_street_scene(street_scan):
    pytest.importorskip("pypatchworkpp")
    xyz, truth = street_scan
    mask = GroundRemover("patchwork", patchwork_sensor_height_m=1.8)(xyz)
    assert _f1(mask, truth) > 0.95


def test_ground_remover_none_and_validation(street_scan):
    xyz, _ = street_scan
    assert not GroundRemover("none")(xyz).any()
    with pytest.raises(ValueError):
        GroundRemover("plane")
    mask, plane = ransac_ground(xyz[:2])
    assert plane is None and not mask.any()
