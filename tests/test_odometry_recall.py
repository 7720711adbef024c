"""Issue 25: registration recall of the radar odometry (hand-made trajectories, a naive reference, its
statistics), its place in summary.json and the table, and the hash of the default config."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from denserradar.geometry.se3 import make_pose, rot_z
from denserradar.odometry.config import OdometryConfig
from denserradar.odometry.trajectory import registration_recall


def straight(n: int, step_m: float = 1.0) -> np.ndarray:
    return np.stack([make_pose(np.eye(3), [i * step_m, 0.0, 0.0]) for i in range(n)])


def naive_recall(est, ref, t_max, r_max_deg) -> float:
    """Pair by pair with scipy's rotation angle and explicit matrix inverses."""
    hits = []
    for i in range(1, len(est)):
        e = np.linalg.inv(np.linalg.inv(ref[i - 1]) @ ref[i]) @ (np.linalg.inv(est[i - 1]) @ est[i])
        angle = np.degrees(Rotation.from_matrix(e[:3, :3]).magnitude())
        hits.append(np.linalg.norm(e[:3, 3]) < t_max and angle < r_max_deg)
    return float(np.mean(hits))


def test_recall_hand_made_trajectory():
    ref = straight(5)
    est = ref.copy()
    est[2:, 0, 3] += 0.05   # pair 1->2 off by 5 cm: recalled
    est[3:, 0, 3] += 0.20   # pair 2->3 off by 20 cm: missed
    est[4] = est[4] @ make_pose(rot_z(np.radians(2.0)), [0, 0, 0])  # pair 3->4 turned 2°: missed
    out = registration_recall(est, ref, max_translation_m=0.1, max_rotation_deg=1.0)
    assert out["pairs"] == 4 and out["recalled"] == 2 and out["recall"] == pytest.approx(0.5)
    np.testing.assert_allclose(out["translation_error_m"], [0.0, 0.05, 0.20, 0.0], atol=1e-12)
    np.testing.assert_allclose(out["rotation_error_deg"], [0, 0, 0, 2.0], atol=1e-9)


def test_recall_is_invariant_to_a_rigid_offset_and_counts_drift_once():
    """Relative errors only: a trajectory moved rigidly as a whole scores 1, and one bad step costs one pair
    (after it the estimate is offset, but every later step is right)."""
    ref = straight(8)
    offset = make_pose(rot_z(0.7), [3.0, -2.0, 1.0])
    assert registration_recall(offset @ ref, ref)["recall"] == 1.0
    est = ref.copy()
    est[4:, 1, 3] += 0.5
    assert registration_recall(est, ref)["recalled"] == 6


def test_recall_matches_the_naive_reference_on_random_trajectories():
    rng = np.random.default_rng(2)
    for _ in range(5):
        n = 12
        ref = np.stack([make_pose(Rotation.from_rotvec(rng.normal(0, 0.3, 3)).as_matrix(), rng.normal(0, 5, 3))
                        for _ in range(n)])
        noise = [make_pose(Rotation.from_rotvec(rng.normal(0, 0.015, 3)).as_matrix(), rng.normal(0, 0.06, 3))
                 for _ in range(n)]
        est = np.stack([r @ e for r, e in zip(ref, noise)])
        got = registration_recall(est, ref, max_translation_m=0.1, max_rotation_deg=1.0)["recall"]
        assert got == pytest.approx(naive_recall(est, ref, 0.1, 1.0))


def test_recall_of_uniform_yaw_errors_is_the_threshold_share():
    """Each step's yaw error uniform in [0, 2°), no translation error: the recall at τ_r = 1° is ≈ 1/2
    (binomial: 2000 pairs give a standard deviation of ~0.011)."""
    rng = np.random.default_rng(0)
    n = 2001
    ref = straight(n)
    est = [ref[0]]
    for i in range(1, n):
        step = make_pose(rot_z(np.radians(rng.uniform(0.0, 2.0))), [0.0, 0.0, 0.0]) @ (np.linalg.inv(ref[i - 1]) @ ref[i])
        est.append(est[-1] @ step)
    out = registration_recall(np.stack(est), ref, max_translation_m=10.0, max_rotation_deg=1.0)
    assert abs(out["recall"] - 0.5) < 4 * 0.5 / np.sqrt(n - 1)


def test_recall_edge_cases_and_bad_inputs():
    assert np.isnan(registration_recall(straight(1), straight(1))["recall"])
    with pytest.raises(ValueError, match="thresholds"):
        registration_recall(straight(3), straight(3), max_translation_m=0.0)
    with pytest.raises(ValueError, match="differ"):
        registration_recall(straight(3), straight(4))
    with pytest.raises(ValueError, match="greater than 0"):
        OdometryConfig(recall_rotation_deg=0)


def test_default_odometry_hash_is_pinned_and_the_thresholds_enter_it_when_set():
    from denserradar.config import config_hash

    default = OdometryConfig().hash_fields()
    assert "recall_translation_m" not in default and "recall_rotation_deg" not in default
    # OdometryConfig() was 2eee813f18b3ad56 from before issue 25 (1fa7041) until the alias search changed
    # (2026-12-25: cost-scored, hysteresis, motion gate), then 8bdb3cf207087ec0 until the native-cell votes
    # (weight_cell_repeats, 2026-12-25): its outputs changed, so its folders are not reused
    assert config_hash(default) == "e36186db0d2dc4d5"
    before = OdometryConfig(alias_search="count", alias_switch_margin=None, max_accel_mps2=None)
    assert config_hash(before.hash_fields()) != config_hash(default)
    assert config_hash(OdometryConfig(weight_cell_repeats=False).hash_fields()) != config_hash(default)
    assert OdometryConfig(recall_translation_m=0.2).hash_fields()["recall_translation_m"] == 0.2


def test_scores_and_table_carry_the_recall():
    from denserradar.odometry.runner import Segment, odometry_table, pool_scores, score_segment

    ref = straight(6)
    est = ref.copy()
    est[3:, 0, 3] += 0.3  # one pair missed of 5
    n = len(ref)
    seg = Segment("1", list(range(1, n + 1)), np.arange(n) / 10.0, est, np.zeros((n, 3)), np.r_[False, [True] * (n - 1)],
                  ["first"] + ["ok"] * (n - 1), np.full(n, 100), np.full(n, 50), reference=ref,
                  reference_velocities_mps=np.zeros((n, 3)))
    seg.scores = score_segment(seg, OdometryConfig())
    assert seg.scores["registration_recall"] == pytest.approx(0.8) and seg.scores["recall_pairs"] == 5
    other = Segment("2", [1, 2, 3], np.arange(3) / 10.0, straight(3), np.zeros((3, 3)), np.r_[False, True, True],
                    ["first", "ok", "ok"], np.full(3, 100), np.full(3, 50), reference=straight(3),
                    reference_velocities_mps=np.zeros((3, 3)))
    other.scores = score_segment(other, OdometryConfig())
    pooled = pool_scores([seg, other])
    assert pooled["recall_pairs"] == 7 and pooled["registration_recall"] == pytest.approx(6 / 7)  # pooled over pairs
    table = odometry_table({"m": pooled})
    assert "reg. recall" in table.splitlines()[0] and "| 85.7 % |" in table
