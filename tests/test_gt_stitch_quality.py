"""Stitching kernels and the quality metrics: hand cases, naive references, invariants."""

import numpy as np
import pytest

from denserradar.geometry.se3 import make_pose, rot_z
from denserradar.gt.quality import voxel_precision_recall
from denserradar.gt.stitch import stitch_dynamic, stitch_static, transform_f32
from denserradar.io.types import Box3D


def test_static_stitch_hand_case_and_crop():
    a = np.array([[1.0, 0.0, 0.0]], dtype=np.float32)
    b = np.array([[0.0, 1.0, 0.0], [0.0, 2.0, 0.0]], dtype=np.float32)
    T_b = make_pose(rot_z(np.pi / 2), (10.0, 0.0, 0.0))  # b's (0, 1) -> (10 - 1, 0)
    out = stitch_static([a, b], [np.eye(4), T_b])
    np.testing.assert_allclose(out, [[1, 0, 0], [9, 0, 0], [8, 0, 0]], atol=1e-5)
    out = stitch_static([a, b], [np.eye(4), T_b], keep=lambda xyz: xyz[:, 0] > 8.5)
    np.testing.assert_allclose(out, [[9, 0, 0]], atol=1e-5)
    with pytest.raises(ValueError):
        stitch_static([a], [])


def test_transform_matches_homogeneous_loop_and_keeps_distances():
    rng = np.random.default_rng(0)
    pts = rng.normal(0, 20, (300, 3)).astype(np.float32)
    T = make_pose(rot_z(0.7), (3.0, -2.0, 1.0))
    ref = np.array([(T @ np.append(p, 1.0))[:3] for p in pts.astype(np.float64)])
    got = transform_f32(T, pts)
    np.testing.assert_allclose(got, ref, atol=1e-4)
    d0 = np.linalg.norm(pts[1:] - pts[:-1], axis=1)
    np.testing.assert_allclose(np.linalg.norm(got[1:] - got[:-1], axis=1), d0, rtol=1e-5, atol=1e-4)


def test_dynamic_stitch_moves_box_frame_points_by_frame_k_box():
    box_k = Box3D(5, "Sedan", center=(20.0, 3.0, -1.0), heading_rad=np.pi, size=(4.0, 2.0, 1.5))
    other = Box3D(9, "Sedan", center=(0.0, 0.0, 0.0), heading_rad=0.0, size=(1.0, 1.0, 1.0))
    frames = [{5: np.array([[1.0, 0.0, 0.0]], np.float32)},  # the front of the car, seen in frame j
              {5: np.array([[-1.0, 0.5, 0.2]], np.float32), 7: np.ones((4, 3), np.float32)}]
    pts, ids = stitch_dynamic(frames, [box_k, other])
    # heading π: box x points along −x of the sensor
    np.testing.assert_allclose(pts, [[19.0, 3.0, -1.0], [21.0, 2.5, -0.8]], atol=1e-5)
    np.testing.assert_array_equal(ids, [5, 5])  # track 7 is not in frame k, track 9 has no points
    lift = make_pose(None, (0.0, 0.0, 2.0))
    pts2, _ = stitch_dynamic(frames, [box_k], to_frame=lift)
    np.testing.assert_allclose(pts2, pts + [0, 0, 2], atol=1e-5)


def naive_precision_recall(pred, true, tol):
    def near(c, others):
        return any(np.all(np.abs(np.array(c) - np.array(o)) <= tol) for o in others)
    p = np.mean([near(c, true) for c in pred]) if len(pred) else float("nan")
    r = np.mean([near(c, pred) for c in true]) if len(true) else float("nan")
    return p, r


def test_precision_recall_hand_case_naive_and_identity():
    shape = (10, 6, 8)
    pred = np.array([[1, 1, 1], [5, 2, 3], [9, 5, 7]])
    true = np.array([[1, 1, 1], [6, 2, 3], [0, 0, 7], [3, 3, 3]])
    exact = voxel_precision_recall(pred, true, shape)
    assert exact["precision"] == pytest.approx(1 / 3) and exact["recall"] == pytest.approx(1 / 4)
    tol1 = voxel_precision_recall(pred, true, shape, tolerance_cells=1)
    assert tol1["precision"] == pytest.approx(2 / 3) and tol1["recall"] == pytest.approx(2 / 4)
    rng = np.random.default_rng(1)
    a = np.unique(rng.integers(0, [10, 6, 8], (40, 3)), axis=0)
    b = np.unique(rng.integers(0, [10, 6, 8], (40, 3)), axis=0)
    for tol in (0, 1, 2):
        got = voxel_precision_recall(a, b, shape, tolerance_cells=tol)
        assert (got["precision"], got["recall"]) == pytest.approx(naive_precision_recall(a, b, tol))
    same = voxel_precision_recall(a, a, shape)
    assert same == {"precision": 1.0, "recall": 1.0}
    assert np.isnan(voxel_precision_recall(np.zeros((0, 3), int), a, shape)["precision"])
