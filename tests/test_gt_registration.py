"""Scan-to-map point-to-plane registration: hand case, degenerate corridor with the motion prior, odometry."""

import numpy as np
import pytest
from gt_world import World, WorldBox, labels_of, raycast, street_world

from denserradar.geometry.se3 import invert, make_pose, rot_z
from denserradar.gt.quality import trajectory_errors
from denserradar.gt.registration import (
    MapIcpOdometry,
    plane_normals,
    plane_register,
    se3_exp_approx,
    voxel_downsample,
)
from denserradar.gt.split import split_scan


def _grid_plane(origin, u, v, n_u=30, n_v=30, step=0.2):
    a, b = np.meshgrid(np.arange(n_u) * step, np.arange(n_v) * step, indexing="ij")
    return np.asarray(origin) + a.reshape(-1, 1) * np.asarray(u) + b.reshape(-1, 1) * np.asarray(v)


def test_voxel_downsample_hand_case():
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [1.5, 0.0, 0.0]])
    out = voxel_downsample(pts, 1.0)
    np.testing.assert_allclose(sorted(map(tuple, out)), [(0.2, 0.2, 0.2), (1.5, 0.0, 0.0)])


def test_plane_normals_of_a_plane_and_a_line():
    plane = _grid_plane([0, 0, 0], [1, 0, 0], [0, 1, 0])
    n = plane_normals(plane, 10)
    np.testing.assert_allclose(np.abs(n[:, 2]), 1.0, atol=1e-9)
    line = np.stack([np.arange(50) * 0.1, np.zeros(50), np.zeros(50)], 1)
    assert np.all(plane_normals(line, 10) == 0)  # a ring-like line has no normal


def test_three_planes_recover_a_known_motion_exactly():
    # floor and two walls (6 m × 6 m: the lever arm that compares rotation with translation is scaled down to
    # the scene's size); every direction is constrained; noise-free → exact
    cloud = np.concatenate([_grid_plane([0, 0, 0], [1, 0, 0], [0, 1, 0]),
                            _grid_plane([0, 0, 0], [1, 0, 0], [0, 0, 1]),
                            _grid_plane([0, 0, 0], [0, 1, 0], [0, 0, 1])])
    truth = make_pose(rot_z(0.01), (0.05, -0.03, 0.02))
    source = (cloud - truth[:3, 3]) @ truth[:3, :3]  # truth⁻¹ · cloud: source seen from the moved sensor
    res = plane_register(source, cloud, plane_normals(cloud, 10), np.eye(4), gate_m=1.0, degeneracy_ratio=1e-2,
                         lever_arm_m=2.0)
    np.testing.assert_allclose(res.T, truth, atol=1e-6)
    assert res.degenerate_directions == 0 and res.inlier_ratio > 0.99


def test_se3_exp_approx_is_a_rigid_transform():
    T = se3_exp_approx(np.array([0.1, -0.2, 0.3, 1.0, 2.0, 3.0]))
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])


def _corridor_world(n_frames=4, speed=0.8, noise=0.01):
    boxes = [WorldBox((40.0, 6.0, 3.0), (400.0, 0.5, 6.0)), WorldBox((40.0, -6.0, 3.0), (400.0, 0.5, 6.0))]  # ends out of range
    poses = np.stack([make_pose(None, (k * speed, 0.0, 1.8)) for k in range(n_frames)])
    return World(boxes, poses, n_rings=32, n_columns=512, noise_m=noise)


def test_degenerate_corridor_keeps_the_prior_along_the_road():
    """Two endless walls and a flat ground: nothing constrains x. With the degeneracy handling the motion
    prior keeps x while y, z and the rotations are registered; without it x wanders."""
    world = _corridor_world()
    xyz0, _, _ = raycast(world, 0)
    xyz1, _, _ = raycast(world, 1)
    truth = invert(world.ego_poses[0]) @ world.ego_poses[1]  # scan 1 → scan 0
    target = voxel_downsample(xyz0, 0.3)
    normals = plane_normals(target, 10)
    source = voxel_downsample(xyz1, 0.6)
    prior = truth @ make_pose(rot_z(0.01), (0.0, 0.15, 0.05))  # the right x, wrong y, z and yaw
    res = plane_register(source, target, normals, prior, gate_m=1.0, degeneracy_ratio=1e-2)
    err = invert(truth) @ res.T
    assert res.degenerate_directions >= 1
    assert np.linalg.norm(err[:3, 3]) < 0.01  # y and z corrected, x kept
    assert abs(np.arctan2(err[1, 0], err[0, 0])) < np.deg2rad(0.05)
    # a wrong prior along x stays wrong along x (the scans cannot tell) but nothing else is disturbed
    shifted = truth @ make_pose(None, (0.3, 0.1, 0.0))
    res2 = plane_register(source, target, normals, shifted, gate_m=1.0, degeneracy_ratio=1e-2)
    err2 = invert(truth) @ res2.T
    assert err2[0, 3] == pytest.approx(0.3, abs=0.02) and abs(err2[1, 3]) < 0.01
    # without the handling the unconstrained x is moved by the noise, and the Hessian says so
    free = plane_register(source, target, normals, prior, gate_m=1.0, degeneracy_ratio=0.0)
    assert free.min_eigen_ratio < 1e-2 and free.degenerate_directions == 0
    assert abs((invert(truth) @ free.T)[0, 3]) > 0.05


def _scans(world):
    for k in range(world.ego_poses.shape[0]):
        xyz, _, _ = raycast(world, k)
        labels = labels_of(world, k, sequence="s", radar_index=k, lidar_index=k)
        yield split_scan(xyz, labels.boxes)


def test_map_icp_follows_a_known_trajectory():
    world = street_world(n_frames=8, n_columns=512, yaw_rate_rad_per_frame=0.02, noise_m=0.01)
    world.n_rings = 32
    odo = MapIcpOdometry()
    poses = np.stack([odo.next_pose(k, static_xyz=p.static_xyz) for k, p in enumerate(_scans(world))])
    np.testing.assert_allclose(poses[0], np.eye(4))
    err = trajectory_errors(poses, world.ego_poses)
    # ~0.8 m and 1.1° per frame; constant velocity is reached from frame 2 on
    assert err["rpe_m"] < 0.01 and err["rpe_deg"] < 0.05 and err["ate_m"] < 0.02
    d = odo.diagnostics[5]
    assert d["inlier_ratio"] > 0.85 and d["degenerate_directions"] == 0 and d["rms_residual_m"] < 0.05


def test_map_icp_rejects_bad_parameters():
    with pytest.raises(ValueError):
        MapIcpOdometry(voxel_m=0)
    with pytest.raises(ValueError):
        MapIcpOdometry(min_gate_m=3.0, initial_gate_m=2.0)


def test_map_icp_poses_stay_rigid_over_a_long_chain():
    """Regression (a 40-scan K-Radar-like sequence crashed in scipy's ``from_matrix`` on a singular "rotation"):
    the constant-velocity prediction ``P₁ P₀⁻¹ P₁`` with the transpose as inverse amplified the rounding
    of the rotations by 1 + √2 per scan. Three registered scans of a turning street, then 60 scans too
    sparse to register (the prediction carries the chain), then a registered one again."""
    world = street_world(n_frames=3, n_columns=512, yaw_rate_rad_per_frame=0.02, noise_m=0.01)
    world.n_rings = 32
    scans = [p.static_xyz for p in _scans(world)]
    odo = MapIcpOdometry()
    poses = [odo.next_pose(k, static_xyz=xyz) for k, xyz in enumerate(scans)]
    for k in range(3, 63):
        poses.append(odo.next_pose(k, static_xyz=np.zeros((3, 3))))  # < 6 points: no registration
    poses.append(odo.next_pose(63, static_xyz=scans[-1]))  # the crash was here (deviation angle)
    poses = np.stack(poses)
    R = poses[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # the blind scans follow the constant velocity exactly: P_k = P_2 (P_1⁻¹ P_2)^(k-2)
    step = invert(poses[1]) @ poses[2]
    np.testing.assert_allclose(poses[62], poses[2] @ np.linalg.matrix_power(step, 60), atol=1e-8)

