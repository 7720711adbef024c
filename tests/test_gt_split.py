"""Static/dynamic split: point-in-box against a naive loop, hand cases, box-frame storage, ego removal."""

import numpy as np
import pytest

from denserradar.geometry.se3 import invert
from denserradar.gt.split import STATIC, ego_mask, points_in_boxes, split_scan
from denserradar.io.types import Box3D


def naive_points_in_boxes(xyz, boxes, scale, margin):
    out = []
    for p in xyz:
        best, best_d = STATIC, np.inf
        for b, box in enumerate(boxes):
            q = invert(box.pose) @ np.append(p, 1.0)
            half = scale * box.size / 2 + margin
            if all(abs(q[i]) <= half[i] for i in range(3)):
                d = float(q[:3] @ q[:3])
                if d < best_d:
                    best, best_d = b, d
        out.append(best)
    return np.array(out)


def test_hand_case_rotated_box():
    box = Box3D(7, "Sedan", center=(10.0, 0.0, 0.0), heading_rad=np.pi / 2, size=(4.0, 2.0, 1.0))
    # rotated 90°: the 4 m length runs along y
    pts = np.array([[10.0, 1.9, 0.0], [10.9, 0.0, 0.0], [11.1, 0.0, 0.0], [10.0, 0.0, 0.6]], dtype=np.float32)
    np.testing.assert_array_equal(points_in_boxes(pts, [box]), [0, 0, STATIC, STATIC])
    # a margin of 0.2 m takes in the point 1.1 m off the centre across the box and 0.6 m up
    np.testing.assert_array_equal(points_in_boxes(pts, [box], box_margin_m=0.2), [0, 0, 0, 0])
    # scale 0.5 halves every dimension (half extents 1.0 along y, 0.5 across): all four fall outside,
    # a point 0.9 m along the length stays inside
    np.testing.assert_array_equal(points_in_boxes(pts, [box], box_scale=0.5), [STATIC] * 4)
    np.testing.assert_array_equal(points_in_boxes(np.array([[10.0, 0.9, 0.0]]), [box], box_scale=0.5), [0])


def test_matches_naive_reference_with_overlaps():
    rng = np.random.default_rng(0)
    boxes = [Box3D(i, "Sedan", rng.uniform(-5, 5, 3), rng.uniform(-3, 3), rng.uniform(1, 4, 3)) for i in range(5)]
    xyz = rng.uniform(-6, 6, (1500, 3)).astype(np.float32)
    got = points_in_boxes(xyz, boxes, box_scale=1.2, box_margin_m=0.1)
    np.testing.assert_array_equal(got, naive_points_in_boxes(xyz.astype(np.float64), boxes, 1.2, 0.1))
    assert (got != STATIC).sum() > 80  # the test exercises insides and overlaps


def test_uniform_points_fraction_matches_box_volume():
    rng = np.random.default_rng(1)
    box = Box3D(1, "Sedan", (0.0, 0.0, 0.0), 0.7, (4.0, 2.0, 1.5))
    xyz = rng.uniform(-5, 5, (200_000, 3)).astype(np.float32)
    frac = np.mean(points_in_boxes(xyz, [box]) == 0)
    assert frac == pytest.approx(4 * 2 * 1.5 / 1000.0, rel=0.05)


def test_split_scan_stores_objects_in_box_frame_and_drops_ground_under_them():
    box = Box3D(3, "Sedan", center=(8.0, 2.0, -1.0), heading_rad=0.5, size=(4.0, 2.0, 1.6))
    local = np.array([[1.0, 0.5, 0.2], [-1.5, -0.8, 0.7], [0.0, 0.0, -0.79]])  # last: at the bottom (ground)
    world = (box.pose @ np.c_[local, np.ones(3)].T).T[:, :3]
    static = np.array([[20.0, 0.0, 0.0], [0.1, 0.1, 0.0]])  # second one is inside the ego box
    xyz = np.vstack([world, static]).astype(np.float32)
    parts = split_scan(xyz, [box], box_scale=1.1, box_margin_m=0.1, ground_clearance_m=0.15,
                       ego_box_center_m=(0, 0, 0), ego_box_size_m=(2, 2, 2))
    np.testing.assert_allclose(parts.object_points[3], local[:2], atol=1e-5)
    np.testing.assert_array_equal(parts.static_index, [3])
    np.testing.assert_array_equal(parts.kept, [True, True, True, True, False])


def test_ego_mask_and_validation():
    xyz = np.array([[0.2, 0.0, 0.0], [2.0, 0.0, -0.5], [10.0, 0.0, 0.0]], dtype=np.float32)
    np.testing.assert_array_equal(ego_mask(xyz, min_range_m=0.5), [True, False, False])
    np.testing.assert_array_equal(ego_mask(xyz, ego_box_center_m=(1, 0, 0), ego_box_size_m=(3, 2, 2)),
                                  [True, True, False])
    with pytest.raises(ValueError):
        points_in_boxes(xyz, [], box_scale=0.0)
    with pytest.raises(ValueError):
        points_in_boxes(xyz[:, :2], [])
