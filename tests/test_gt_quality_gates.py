"""Quality signals without truth (registration, forward vs backward, map thickness) and the gates they feed;
the GT end to end on a tiny snowy simulated world."""

import numpy as np
import pytest
from gt_world import street_world, write_world

from denserradar.geometry.se3 import make_pose, rot_z
from denserradar.gt.config import GTConfig
from denserradar.gt.quality import QualityGateError, chain_consistency, gate_sequence, surface_thickness
from denserradar.gt.runner import run_gt


def test_surface_thickness_of_a_plane_and_a_smeared_plane():
    rng = np.random.default_rng(0)
    plane = np.c_[rng.uniform(0, 10, (20000, 2)), np.zeros(20000)]
    assert surface_thickness(plane) == pytest.approx(0.0, abs=1e-9)
    # two copies 10 cm apart (a pose error along the normal): σ of a ±5 cm two-point mixture ≈ 5 cm
    smeared = np.concatenate([plane, plane + [0, 0, 0.1]])
    assert surface_thickness(smeared) == pytest.approx(0.05, abs=0.01)  # edges of the copies lower it a bit
    noisy = plane + np.c_[np.zeros((20000, 2)), rng.normal(0, 0.01, 20000)]
    assert surface_thickness(noisy) == pytest.approx(0.01, rel=0.35)  # λ_min of a 20-point fit < σ²


def test_chain_consistency_hand_case():
    fwd = np.stack([make_pose(None, (k, 0, 0)) for k in range(5)])
    bwd = np.stack([make_pose(rot_z(0.2), (3, 1, 0)) @ make_pose(None, (1.02 * k, 0, 0)) for k in range(5)])
    c = chain_consistency(fwd, bwd)
    assert c["fb_rpe_m"] == pytest.approx(0.02) and c["fb_end_m"] == pytest.approx(0.08)


def test_gate_sequence_reasons():
    limits = {"min_inlier_ratio": 0.7, "max_thickness_m": 0.05, "max_fb_rpe_m": None}
    assert gate_sequence({"inlier_ratio": 0.9, "thickness_m": 0.01, "fb_rpe_m": 9.0}, limits) == []
    reasons = gate_sequence({"inlier_ratio": 0.5, "thickness_m": 0.2, "fb_rpe_m": float("nan")}, limits)
    assert len(reasons) == 2 and reasons[0].startswith("inlier_ratio 0.5 < 0.7")


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    world = street_world(n_frames=10, n_columns=512, noise_m=0.01)
    world.n_rings = 32
    root = tmp_path_factory.mktemp("street")
    write_world(world, root, "1", write_radar=False)
    return root, world


def test_a_corrupted_pose_is_flagged_and_strict_refuses_it(street, tmp_path):
    root, world = street
    # this clean street stitches to ~9 mm thick surfaces (1 cm scan noise): the limit is set at 25 mm
    cfg = {"window": 2, "gate": "none",
           "quality": {"thickness_every": 1, "thickness_window": 2, "max_thickness_m": 0.025}}
    clean = run_gt(GTConfig(odometry="map-icp", **cfg), root, tmp_path / "clean", progress=False)
    sig = clean.odometry["1"]
    assert clean.flags == {}
    assert sig["inlier_ratio"] > 0.9 and sig["fb_rpe_m"] < 0.01 and sig["thickness_m"] < 0.03
    # the same scans with one pose moved by 0.3 m: the stitched map around it is smeared
    poses = world.ego_poses.copy()
    poses[5] = poses[5] @ make_pose(rot_z(0.02), (0.3, 0.2, 0.0))
    np.savez(tmp_path / "bad.npz", lidar_index=np.arange(1, 11), poses=poses)
    bad_cfg = GTConfig(odometry=f"file:{tmp_path / 'bad.npz'}", **cfg)
    bad = run_gt(bad_cfg, root, tmp_path / "bad", progress=False)
    assert bad.odometry["1"]["thickness_m"] > 2 * sig["thickness_m"]
    assert "1" in bad.flags and "thickness_m" in bad.flags["1"][0]
    assert bad.per_sequence()[0]["flagged"].startswith("thickness_m")
    with pytest.raises(QualityGateError, match="sequence 1: thickness_m"):
        run_gt(bad_cfg, root, tmp_path / "bad_strict", progress=False, strict=True)


def test_end_to_end_on_a_tiny_snowy_world(tmp_path):
    from denserradar.synth.sequence import synthesize_dataset

    synthesize_dataset(tmp_path / "snow", sequences=1, frames=5, preset="mini", seed=11, weather="heavysnow")
    summary = run_gt(GTConfig(window=2, gate="none"), tmp_path / "snow", tmp_path / "gt", progress=False)
    row = summary.per_sequence()[0]
    assert row["done"] == 5 and row["failed"] == 0
    # the weather filter was on by itself (description.txt says heavysnow) and removed the particles
    assert row["weather_removed"] > 100
    assert row["weather_removed_recall"] > 0.9 and row["weather_removed_precision"] > 0.6
    assert row["odometry_ate_m"] < 0.1 and np.isfinite(row["precision_tol1"])
    assert np.isfinite(row["thickness_m"]) and np.isfinite(row["inlier_ratio"])
