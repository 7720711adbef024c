"""Quality signals without truth (registration, forward vs backward, map thickness) and the gates they feed;
the GT end to end on a tiny snowy simulated world."""

import numpy as np
import pytest
from gt_world import street_world, write_world

from denserradar.geometry.se3 import make_pose, rot_z
from denserradar.gt.config import GTConfig
from denserradar.gt.quality import (
    QualityGateError,
    chain_consistency,
    gate_sequence,
    scan_misfit,
    surface_thickness,
)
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


def test_scan_misfit_hand_case():
    # two neighbour scans see the floor z = 0 on a 0.1 m grid; the scan's points lie 3 cm above it
    g = np.arange(0.0, 2.0, 0.1)
    floor = np.array([(x, y, 0.0) for x in g for y in g])
    scan = np.array([(0.55, 0.55, 0.03), (1.05, 0.95, 0.03), (0.45, 1.35, 0.03)])
    assert scan_misfit(scan, [floor, floor + [0.05, 0.05, 0.0]]) == pytest.approx(0.03, abs=1e-9)
    # a scan far from every neighbour has no support; no neighbours at all: NaN
    assert np.isnan(scan_misfit(scan + [0, 0, 5.0], [floor]))
    assert np.isnan(scan_misfit(scan, []))


def _naive_misfit(points, others, neighbours=5, radius_m=0.5, min_support=8):
    out = []
    for p in points:
        pool = []
        for o in others:
            d = np.linalg.norm(o - p, axis=1)
            order = np.argsort(d)[:neighbours]
            pool.extend(o[i] for i in order if d[i] <= radius_m)
        if len(pool) < min_support:
            continue
        pool = np.array(pool)
        c = pool.mean(axis=0)
        n = np.linalg.svd(pool - c)[2][-1]
        out.append(abs(n @ (p - c)))
    return float(np.median(out)) if out else float("nan")


def test_scan_misfit_matches_a_naive_loop():
    rng = np.random.default_rng(1)
    # a bumpy surface seen by three scans with noise, the scan slightly off
    xy = rng.uniform(0, 3, (600, 2))
    surf = np.c_[xy, 0.2 * np.sin(xy[:, 0] * 2)]
    others = [surf[i::3] + rng.normal(0, 0.01, (200, 3)) for i in range(3)]
    scan = surf[:150] + [0, 0, 0.02] + rng.normal(0, 0.01, (150, 3))
    assert scan_misfit(scan, others, samples=150) == pytest.approx(_naive_misfit(scan, others), rel=1e-9)


def test_scan_misfit_statistics_noise_level_and_offset():
    """Noise-only misfit of a plane ~ the median of |N(0, σ²(1 + 1/K))| = 0.674 σ; an offset d dominates it."""
    rng = np.random.default_rng(2)
    sigma = 0.01

    def plane(n):
        return np.c_[rng.uniform(0, 20, (n, 2)), rng.normal(0, sigma, n)]

    others = [plane(40000) for _ in range(4)]
    clean = scan_misfit(plane(40000), others, samples=3000)
    assert clean == pytest.approx(0.674 * sigma * np.sqrt(1 + 1 / 20), rel=0.1)
    shifted = scan_misfit(plane(40000) + [0, 0, 0.1], others, samples=3000)
    assert shifted == pytest.approx(0.1, abs=0.01)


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


def test_a_corrupted_pose_is_flagged_with_the_default_limits_and_strict_refuses_it(street, tmp_path):
    """Default quality config (window and gate only change the GT): the clean street passes, one pose moved by
    0.3 m / 1.1° is flagged by the worst scan's misfit, wherever it is (the middle, the last scan)."""
    root, world = street
    cfg = {"window": 2, "gate": "none"}
    limits = GTConfig().quality
    clean = run_gt(GTConfig(**cfg), root, tmp_path / "clean", progress=False)  # default odometry
    sig = clean.odometry["1"]
    assert clean.flags == {}
    assert sig["scan_misfit_m"] < limits.max_scan_misfit_m / 3  # ~6 mm with 1 cm scan noise
    assert sig["inlier_ratio"] > 0.9 and sig["fb_rpe_m"] < 0.01
    for k, strict in ((5, False), (9, True)):
        poses = world.ego_poses.copy()
        poses[k] = poses[k] @ make_pose(rot_z(0.02), (0.3, 0.2, 0.0))
        np.savez(tmp_path / f"bad{k}.npz", lidar_index=np.arange(1, 11), poses=poses)
        bad_cfg = GTConfig(odometry=f"file:{tmp_path / f'bad{k}.npz'}", **cfg)
        if strict:
            with pytest.raises(QualityGateError, match="sequence 1: scan_misfit_m"):
                run_gt(bad_cfg, root, tmp_path / f"bad{k}", progress=False, strict=True)
            continue
        bad = run_gt(bad_cfg, root, tmp_path / f"bad{k}", progress=False)
        assert bad.odometry["1"]["scan_misfit_m"] > 3 * limits.max_scan_misfit_m
        assert bad.odometry["1"]["scan_misfit_worst_frame"] == k + 1  # radar index of the moved scan
        assert "1" in bad.flags and any("scan_misfit_m" in r for r in bad.flags["1"])
        assert "scan_misfit_m" in bad.per_sequence()[0]["flagged"]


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
