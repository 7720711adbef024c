"""Odometry on a known trajectory, pose files, and the trajectory error metrics."""

import numpy as np
import pytest

from denserradar.errors import DataFormatError, MissingDataError
from denserradar.geometry.se3 import make_pose, rot_z
from denserradar.gt.features import extract_features
from denserradar.gt.odometry import LoamIcpOdometry, PoseTable, relative_pose
from denserradar.gt.quality import trajectory_errors
from denserradar.gt.split import split_scan
from gt_world import labels_of, raycast, street_world


def _scans(world):
    for k in range(world.ego_poses.shape[0]):
        xyz, ring, _ = raycast(world, k)
        labels = labels_of(world, k, sequence="s", radar_index=k, lidar_index=k)
        parts = split_scan(xyz, labels.boxes)
        yield parts, ring[parts.static_index]


@pytest.fixture(scope="module")
def turning_world():
    world = street_world(n_frames=6, n_columns=512, yaw_rate_rad_per_frame=0.02)
    world.n_rings = 32
    return world


def test_loam_icp_follows_a_known_trajectory(turning_world):
    odo = LoamIcpOdometry()
    poses = [odo.next_pose(k, static_xyz=p.static_xyz, features=extract_features(p.static_xyz, ring))
             for k, (p, ring) in enumerate(_scans(turning_world))]
    np.testing.assert_allclose(poses[0], np.eye(4))
    err = trajectory_errors(np.stack(poses), turning_world.ego_poses)
    # ~0.9 m and 1.1° per frame of true motion; the estimate is within 2 cm and 0.05° per frame
    assert err["rpe_m"] < 0.02 and err["rpe_deg"] < 0.05 and err["ate_m"] < 0.05


def test_kiss_icp_backend_runs_and_moves_forward(turning_world):
    pytest.importorskip("kiss_icp")
    from denserradar.gt.odometry import KissIcpOdometry

    odo = KissIcpOdometry(max_range_m=80.0)
    poses = np.stack([odo.next_pose(k, static_xyz=p.static_xyz) for k, (p, _) in enumerate(_scans(turning_world))])
    true_x = (np.linalg.inv(turning_world.ego_poses[0]) @ turning_world.ego_poses[-1])[0, 3]
    assert poses.shape == (6, 4, 4)
    assert 0.5 * true_x < poses[-1][0, 3] < 1.5 * true_x


def test_trajectory_errors_hand_case():
    truth = np.stack([make_pose(None, (k, 0, 0)) for k in range(4)])
    est = np.stack([make_pose(rot_z(0.3), (5, 5, 0)) @ make_pose(None, (1.1 * k, 0, 0)) for k in range(4)])
    err = trajectory_errors(est, truth)  # re-anchored: only the 10 % scale error remains
    assert err["rpe_m"] == pytest.approx(0.1)
    assert err["end_drift_m"] == pytest.approx(0.3)
    assert err["ate_m"] == pytest.approx(np.sqrt((0 + 0.01 + 0.04 + 0.09) / 4))
    assert err["rpe_deg"] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError):
        trajectory_errors(est[:2], truth)


def test_pose_table_files(tmp_path):
    poses = np.stack([make_pose(rot_z(0.1 * k), (k, 0, 0)) for k in range(3)])
    np.save(tmp_path / "seq.npy", poses)
    table = PoseTable.load(tmp_path / "seq.npy")  # rows are LiDAR indices 1, 2, 3
    np.testing.assert_allclose(table.pose(2), poses[1])
    np.savez(tmp_path / "7.npz", lidar_index=np.array([10, 11, 12]), poses=poses)
    folder = PoseTable.for_sequence(f"file:{tmp_path}", "7", None)
    np.testing.assert_allclose(folder.next_pose(12), poses[2])
    np.testing.assert_allclose(relative_pose(poses[0], poses[1]) @ np.array([0, 0, 0, 1.0]), [1, 0, 0, 1])
    with pytest.raises(DataFormatError):
        table.pose(99)
    with pytest.raises(MissingDataError):
        PoseTable.for_sequence(f"file:{tmp_path}", "8", None)
    np.save(tmp_path / "bad.npy", np.zeros((3, 3, 3)))
    with pytest.raises(DataFormatError):
        PoseTable.load(tmp_path / "bad.npy")
