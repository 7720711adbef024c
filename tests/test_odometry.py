"""Radar odometry: Doppler ego-velocity, rotation registration, trajectory metrics (hand-made answers)."""

from __future__ import annotations

import numpy as np
import pytest

from denserradar.errors import DataFormatError
from denserradar.geometry.grid import RadarGrid
from denserradar.geometry.se3 import invert, make_pose, rot_x, rot_z
from denserradar.odometry.doppler import (
    DopplerParams,
    cell_repeat_weights,
    collapse_cell_repeats,
    estimate_ego_velocity,
    search_velocity,
    unwrap_with_prior,
    wrap,
    wrapped_cost,
)
from denserradar.odometry.registration import RadarOdometry, RegistrationParams, align_rotation
from denserradar.odometry.trajectory import (
    align_se3,
    ate,
    path_length,
    read_tum,
    rpe_kitti,
    rpe_lengths,
    velocities_from_poses,
    velocity_error,
    write_tum,
)

SPAN = RadarGrid.kradar().doppler_span_mps  # 3.865 m/s


def fov_points(n, rng, *, r=(3.0, 60.0), az_deg=47.0, el_deg=15.0):
    rr = rng.uniform(*r, n)
    az = np.deg2rad(rng.uniform(-az_deg, az_deg, n))
    el = np.deg2rad(rng.uniform(-el_deg, el_deg, n))
    return np.c_[rr * np.cos(el) * np.cos(az), rr * np.cos(el) * np.sin(az), rr * np.sin(el)]


def radial(xyz, v):
    u = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    return -u @ np.asarray(v, float)


# ------------------------------------------------------------------------------------------- Doppler
def test_ego_velocity_hand_case_three_axis_points():
    # points straight ahead, left and up: d = -v along each axis, so v = -(d_x, d_y, d_z) exactly
    xyz = np.array([[10.0, 0, 0], [0, 10.0, 0], [0, 0, 10.0]] * 4)
    v = np.array([1.2, -0.3, 0.1])
    e = estimate_ego_velocity(xyz, radial(xyz, v), params=DopplerParams(min_inliers=3))
    assert e.ok and e.num_inliers == 12
    np.testing.assert_allclose(e.velocity_mps, v, atol=1e-12)


def test_ego_velocity_matches_plain_least_squares_and_its_covariance():
    rng = np.random.default_rng(0)
    xyz = fov_points(400, rng)
    v = np.array([4.0, 0.2, -0.05])
    sigma = 0.03
    d = radial(xyz, v) + rng.normal(0, sigma, len(xyz))
    u = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    naive = np.linalg.lstsq(-u, d, rcond=None)[0]  # the naive reference (no outliers: every point inlier)
    wide = estimate_ego_velocity(xyz, d, params=DopplerParams(inlier_threshold_mps=5.0))  # Cauchy weights ≈ 1
    assert wide.inliers.all()
    np.testing.assert_allclose(wide.velocity_mps, naive, atol=1e-5)
    e = estimate_ego_velocity(xyz, d)
    assert e.inliers.all()
    np.testing.assert_allclose(e.velocity_mps, naive, atol=0.2 * np.sqrt(np.diag(e.covariance)).max())
    # statistical property: over repeated noise draws the spread matches the reported covariance
    ests = np.array([estimate_ego_velocity(xyz, radial(xyz, v) + rng.normal(0, sigma, len(xyz))).velocity_mps
                     for _ in range(150)])
    predicted = np.sqrt(np.diag(e.covariance))
    theory = sigma * np.sqrt(np.diag(np.linalg.inv(u.T @ u)))  # σ² (UᵀU)⁻¹ of least squares
    np.testing.assert_allclose(predicted, theory, rtol=0.1)
    np.testing.assert_allclose(ests.std(0), predicted, rtol=0.25)  # 150 draws: ~6 % sampling error
    assert np.all(np.abs(ests.mean(0) - v) < 4 * predicted / np.sqrt(150))


def test_ego_velocity_robust_to_movers_and_aliasing_without_prior():
    rng = np.random.default_rng(1)
    xyz = fov_points(1500, rng)
    v = np.array([12.0, 0.4, 0.05])  # radial speeds up to 12 m/s, wrapped into ±1.93 m/s
    d = radial(xyz, v) + rng.normal(0, 0.04, len(xyz))
    movers = rng.random(len(xyz)) < 0.3
    d[movers] += rng.choice([-1, 1], movers.sum()) * rng.uniform(1.0, 8.0, movers.sum())
    e = estimate_ego_velocity(xyz, wrap(d, SPAN), span_mps=SPAN)
    assert e.ok and e.searched
    np.testing.assert_allclose(e.velocity_mps, v, atol=0.03)
    assert e.inliers[~movers].mean() > 0.98
    # wrapped movers land in the static band by chance about threshold·2 / span of the time
    assert (~e.inliers[movers]).mean() > 0.8
    # unwrapped radial velocities of the statics are the true (unaliased) ones
    np.testing.assert_allclose(e.radial_mps[~movers & e.inliers], d[~movers & e.inliers], atol=1e-9)


def test_prior_unwrap_agrees_with_the_search_and_a_bad_prior_is_recovered():
    rng = np.random.default_rng(2)
    xyz = fov_points(600, rng)
    v = np.array([7.5, -0.2, 0.0])
    m = wrap(radial(xyz, v) + rng.normal(0, 0.03, len(xyz)), SPAN)
    searched = estimate_ego_velocity(xyz, m, span_mps=SPAN)
    tracked = estimate_ego_velocity(xyz, m, span_mps=SPAN, prior_mps=v + [0.6, 0.3, 0.0],
                                    expected_inliers=searched.num_inliers)
    assert not tracked.searched
    np.testing.assert_allclose(tracked.velocity_mps, searched.velocity_mps, atol=1e-9)
    # a prior a whole span off explains almost nothing and triggers the search
    wrong = estimate_ego_velocity(xyz, m, span_mps=SPAN, prior_mps=v + [SPAN, 0, 0],
                                  expected_inliers=searched.num_inliers)
    assert wrong.searched
    np.testing.assert_allclose(wrong.velocity_mps, v, atol=0.02)


def test_unwrap_and_search_hand_cases():
    u = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    # truth d = (-5, 0.5); measured wrapped; prior (4.8, -0.4) predicts (-4.8, 0.4)
    m = wrap(np.array([-5.0, 0.5]), 4.0)
    np.testing.assert_allclose(m, [-1.0, 0.5])
    np.testing.assert_allclose(unwrap_with_prior(u, m, np.array([4.8, -0.4, 0]), 4.0), [-5.0, 0.5])
    rng = np.random.default_rng(3)
    xyz = fov_points(300, rng)
    g, count = search_velocity(xyz / np.linalg.norm(xyz, axis=1, keepdims=True),
                               wrap(radial(xyz, [9.0, 1.0, 0]), SPAN), SPAN)
    np.testing.assert_allclose(g[:2], [9.0, 1.0], atol=0.06)
    assert count == 300


def test_wrapped_cost_hand_case():
    u = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])
    # v = (2, 0, 0): residuals wrap(m + u·v) over a 4 m/s span: wrap(-1.9 + 2) = 0.1, wrap(0.3) = 0.3 -> capped
    # at the 0.25 threshold, wrap(1.9 + 2) = wrap(3.9) = -0.1
    m = np.array([-1.9, 0.3, 1.9])
    assert wrapped_cost(u, m, np.array([2.0, 0, 0]), 4.0) == pytest.approx(0.1 + 0.25 + 0.1)


def band_directions(n, rng, az_deg=(-46.0, 0.0), el_deg=5.0):
    az = np.deg2rad(rng.uniform(*az_deg, n))
    el = np.deg2rad(rng.uniform(-el_deg, el_deg, n))
    return np.c_[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]


def test_search_prefers_the_tight_fit_to_a_loose_alias_with_more_points_within_the_threshold():
    # A cloud concentrated in a 46 deg azimuth band (DenserRadar's on the demo's snow world): the alias
    # v + delta with |delta| ~ one span fits every static point of the band to within ~0.24 m/s, loosely; a
    # group of movers beside the band whose Doppler happens to match the alias adds points that only it fits.
    rng = np.random.default_rng(11)
    v = np.array([2.12, 0.0, 0.0])
    alias = np.array([5.75, -1.65, 0.0])
    u_static, u_movers = band_directions(500, rng), band_directions(100, rng, az_deg=(5.0, 15.0))
    u = np.r_[u_static, u_movers]
    m = wrap(np.r_[-u_static @ v, -u_movers @ alias] + rng.normal(0, 0.04, 600), SPAN)
    within = lambda w: int((np.abs(wrap(m + u @ w, SPAN)) <= 0.25).sum())  # noqa: E731
    assert within(alias) > within(v) + 50  # the premise: counted within one bin, the alias wins
    assert wrapped_cost(u, m, v, SPAN) < 0.9 * wrapped_cost(u, m, alias, SPAN)  # and by cost, the truth
    g, _ = search_velocity(u, m, SPAN, DopplerParams(search_points=600))
    np.testing.assert_allclose(g[:2], v[:2], atol=0.06)
    # the estimator before (points counted within the threshold) takes the alias
    g_count, _ = search_velocity(u, m, SPAN, DopplerParams(search_points=600, search_score="count"))
    assert np.hypot(*(g_count[:2] - alias[:2])) < 0.2
    e = estimate_ego_velocity(u * 20.0, m, span_mps=SPAN)
    assert e.ok and e.searched
    np.testing.assert_allclose(e.velocity_mps[:2], v[:2], atol=0.05)


def test_a_hard_frame_does_not_hand_the_track_to_an_alias_but_a_clearly_better_fit_does():
    # Every point within 15 deg of boresight and a noisy column: v and its copy v - span·x̂ fit almost equally
    # (truncated costs 32.3 and 33.4 m/s). A track on the copy that explains fewer points than expected (forcing
    # the search) keeps its alias: the search's (true) fit is better, but not by the switch margin; with no
    # margin it takes over. With the points spread in azimuth the truth fits far better and replaces the copy.
    rng = np.random.default_rng(12)
    v = np.array([3.0, 0.0, 0.0])
    copy = v - [SPAN, 0, 0]
    u = band_directions(400, rng, az_deg=(-15.0, 15.0), el_deg=2.0)
    m = wrap(-u @ v + rng.normal(0, 0.1, 400), SPAN)
    kept = estimate_ego_velocity(u * 20.0, m, span_mps=SPAN, prior_mps=copy, expected_inliers=4000)
    assert kept.searched and kept.velocity_mps[0] == pytest.approx(copy[0], abs=0.1)
    switched = estimate_ego_velocity(u * 20.0, m, span_mps=SPAN, prior_mps=copy, expected_inliers=4000,
                                     params=DopplerParams(switch_margin=0.0))
    assert switched.searched and switched.velocity_mps[0] == pytest.approx(3.0, abs=0.05)
    u_wide = band_directions(400, rng, az_deg=(-40.0, 40.0))
    m_wide = wrap(-u_wide @ v + rng.normal(0, 0.02, 400), SPAN)
    moved = estimate_ego_velocity(u_wide * 20.0, m_wide, span_mps=SPAN, prior_mps=copy, expected_inliers=4000)
    assert moved.searched and moved.velocity_mps[0] == pytest.approx(3.0, abs=0.05)
    # without hysteresis (the estimator before) the search's answer always replaces the track's
    replaced = estimate_ego_velocity(u * 20.0, m, span_mps=SPAN, prior_mps=copy, expected_inliers=4000,
                                     params=DopplerParams(switch_margin=None))
    assert replaced.velocity_mps[0] == pytest.approx(3.0, abs=0.05)
    with pytest.raises(ValueError, match="switch_margin"):
        DopplerParams(switch_margin=1.0)
    with pytest.raises(ValueError, match="search_score"):
        DopplerParams(search_score="votes")


def test_motion_gate_keeps_a_tracked_frame_off_a_large_movers_consensus():
    # Slow ego (0.65 m/s, nothing aliased) and a frame where one big mover's points outnumber the static ones:
    # without a gate RANSAC's largest consensus is the mover's "ego velocity" 1.5 m/s away; with the previous
    # frame's estimate as prior and a gate of 1 m/s (8 m/s² · 0.1 s + 0.2), the static solution is kept.
    rng = np.random.default_rng(13)
    v = np.array([0.65, 0.0, 0.0])
    mover_apparent = np.array([0.2, -1.4, 0.0])  # |Δ| ≈ 1.5 m/s
    u_static, u_mover = band_directions(300, rng, az_deg=(-45, 45)), band_directions(500, rng, az_deg=(-45, 45))
    u = np.r_[u_static, u_mover]
    m = np.r_[-u_static @ v, -u_mover @ mover_apparent] + rng.normal(0, 0.03, 800)
    free = estimate_ego_velocity(u * 20.0, wrap(m, SPAN), span_mps=SPAN, prior_mps=v, expected_inliers=300)
    np.testing.assert_allclose(free.velocity_mps[:2], mover_apparent[:2], atol=0.05)
    gated = estimate_ego_velocity(u * 20.0, wrap(m, SPAN), span_mps=SPAN, prior_mps=v, expected_inliers=300,
                                  max_change_mps=1.0)
    np.testing.assert_allclose(gated.velocity_mps[:2], v[:2], atol=0.03)  # vz: ±5° elevation observes it weakly
    assert gated.inliers[:300].mean() > 0.95 and gated.inliers[300:].mean() < 0.3  # movers seen along Δ

    # unaliased measurements (no span) take the same gate
    plain = estimate_ego_velocity(u * 20.0, m, prior_mps=v, max_change_mps=1.0)
    np.testing.assert_allclose(plain.velocity_mps[:2], v[:2], atol=0.03)
    # the odometry opens the gate with the time step: 8 m/s² over 0.1 s (+0.2) holds, over 1 s (8.2 m/s) not
    for dt, expect in ((0.1, v), (1.0, mover_apparent)):
        odo = RadarOdometry(span_mps=SPAN, registration=RegistrationParams(min_points=10 ** 6))
        odo.process(u_static * 20.0, wrap(-u_static @ v, SPAN), 0.0)
        fr = odo.process(u * 20.0, wrap(m, SPAN), dt)
        np.testing.assert_allclose(fr.ego.velocity_mps[:2], expect[:2], atol=0.05)
    with pytest.raises(ValueError, match="max_accel_mps2"):
        DopplerParams(max_accel_mps2=0.0)


def test_planar_ego_velocity_hand_case_and_against_the_3d_fit():
    # two directions in the horizontal plane fix (vx, vy) exactly: d = -(u_x vx + u_y vy)
    xyz = np.array([[10.0, 0, 0], [0, 10.0, 0], [10.0, 10.0, 0]] * 4)
    v = np.array([3.0, -0.5, 0.0])
    e = estimate_ego_velocity(xyz, radial(xyz, v), params=DopplerParams(planar=True, min_inliers=3))
    np.testing.assert_allclose(e.velocity_mps, v, atol=1e-9)
    # points spread in elevation, a level drive with movers: planar and 3D agree in x-y; planar's v_z is exactly 0
    # with zero variance, and its x-y variance is no larger than the 3D fit's (one unknown fewer)
    rng = np.random.default_rng(14)
    xyz = fov_points(800, rng, el_deg=5.0)
    d = radial(xyz, [6.0, 0.3, 0.0]) + rng.normal(0, 0.05, 800)
    movers = rng.random(800) < 0.25
    d[movers] += rng.uniform(1.0, 5.0, movers.sum())
    full = estimate_ego_velocity(xyz, d)
    flat = estimate_ego_velocity(xyz, d, params=DopplerParams(planar=True))
    assert flat.velocity_mps[2] == 0.0 and flat.covariance[2, 2] == 0.0
    np.testing.assert_allclose(flat.velocity_mps[:2], [6.0, 0.3], atol=0.02)
    np.testing.assert_allclose(flat.velocity_mps[:2], full.velocity_mps[:2], atol=0.02)
    assert np.all(np.diag(flat.covariance)[:2] <= np.diag(full.covariance)[:2] * 1.05)
    assert flat.inliers[~movers].mean() > 0.97
    # aliased: the planar fit unwraps the same way
    flat_w = estimate_ego_velocity(xyz, wrap(d, SPAN), span_mps=SPAN, params=DopplerParams(planar=True))
    np.testing.assert_allclose(flat_w.velocity_mps[:2], [6.0, 0.3], atol=0.02)
    from denserradar.odometry.config import OdometryConfig

    assert OdometryConfig(ego_motion="planar").doppler_params().planar


def test_ego_velocity_bad_inputs():
    xyz = np.random.default_rng(4).normal(size=(20, 3)) * 10
    with pytest.raises(DataFormatError, match="Doppler column is all NaN"):
        estimate_ego_velocity(xyz, np.full(20, np.nan), source="x.npy")
    with pytest.raises(DataFormatError, match=r"x\.npy.*\(N, 3\)"):
        estimate_ego_velocity(xyz, np.zeros(19), source="x.npy")
    empty = estimate_ego_velocity(np.zeros((0, 3)), np.zeros(0))
    assert not empty.ok and np.isnan(empty.velocity_mps).all()
    few = estimate_ego_velocity(xyz[:4], np.zeros(4))
    assert not few.ok


def test_radial_velocity_of_spectra_circular_mean_across_the_wrap():
    grid = RadarGrid.mini()  # 16 bins of 0.2416 m/s, [-1.93, 1.69]
    D = len(grid.doppler_mps)
    spectra = np.full((D, 3), 1e-9)
    spectra[5, 0] = 1.0  # one peak: its bin
    spectra[0, 1] = spectra[D - 1, 1] = 1.0  # straddles the wrap: between the last bin and the first one
    spectra[7, 2] = spectra[8, 2] = 1.0  # two neighbours: half way
    circ = grid.radial_velocity(spectra, "circular")
    assert circ[0] == pytest.approx(grid.doppler_mps[5], abs=1e-6)
    # bins 15 (+1.691) and 0 (-1.933 ≡ +1.933) are neighbours across the wrap: half way is +1.812,
    # where the linear mean says -0.121
    assert circ[1] == pytest.approx(grid.doppler_mps[-1] + grid.doppler_step_mps / 2, abs=1e-6)
    assert grid.radial_velocity(spectra, "weighted")[1] == pytest.approx(np.mean(grid.doppler_mps[[0, D - 1]]), abs=1e-6)
    assert circ[2] == pytest.approx(np.mean(grid.doppler_mps[7:9]), abs=1e-6)
    np.testing.assert_allclose(grid.radial_velocity(spectra, "argmax"), grid.doppler_mps[[5, 0, 7]])
    with pytest.raises(ValueError, match="how"):
        grid.radial_velocity(spectra, "mean")


# ------------------------------------------------------------------------------------ registration
def structured_world(rng, n=4000):
    """A static street: two facades, poles and a ground patch (m, world frame)."""
    parts = [np.c_[rng.uniform(0, 80, n), np.full(n, 8.0) + rng.normal(0, 0.05, n), rng.uniform(-1, 4, n)],
             np.c_[rng.uniform(0, 80, n), np.full(n, -9.0) + rng.normal(0, 0.05, n), rng.uniform(-1, 4, n)]]
    for x0, y0 in zip(rng.uniform(5, 80, 25), rng.choice([-6.0, 6.0], 25)):
        parts.append(np.c_[np.full(80, x0), np.full(80, y0), rng.uniform(-1, 5, 80)])
        parts.append(np.c_[x0 + rng.normal(0, 0.3, 80), y0 + rng.normal(0, 0.3, 80), np.full(80, 5.0)])
    return np.concatenate(parts)


def test_align_rotation_recovers_a_known_yaw_and_rotation():
    rng = np.random.default_rng(5)
    from scipy.spatial import cKDTree

    target = structured_world(rng)
    target = target[np.linalg.norm(target, axis=1) < 60]
    R_true = rot_z(np.deg2rad(1.5))
    t = np.array([0.4, 0.1, 0.0])
    source = (target - t) @ R_true  # target = R source + t
    tree = cKDTree(target)
    R, matched = align_rotation(tree, target, source, np.eye(3), t, max_correspondence_m=1.0, kernel_m=0.5)
    assert matched == len(source)
    np.testing.assert_allclose(R, R_true, atol=1e-6)
    R_true3 = rot_z(np.deg2rad(-1.0)) @ rot_x(np.deg2rad(0.5))
    source3 = (target - t) @ R_true3
    R3, _ = align_rotation(tree, target, source3, np.eye(3), t, max_correspondence_m=1.0, kernel_m=0.5,
                           dof="rotation", iterations=30)
    np.testing.assert_allclose(R3, R_true3, atol=1e-5)


def sensor_frames(world, poses, rng, *, noise=0.0, with_doppler=True, velocities=None, span=None):
    """Per pose: the world points within 60 m in front of the sensor, in its frame, with Doppler."""
    frames = []
    for k, P in enumerate(poses):
        local = (world - P[:3, 3]) @ P[:3, :3]
        keep = (local[:, 0] > 1.0) & (np.linalg.norm(local, axis=1) < 60) & (np.abs(local[:, 1]) < local[:, 0] * 1.1)
        local = local[keep] + rng.normal(0, noise, (keep.sum(), 3))
        d = radial(local, velocities[k]) + rng.normal(0, 0.02, len(local)) if with_doppler else np.full(len(local), np.nan)
        frames.append((local, wrap(d, span) if span else d))
    return frames


def constant_turn_poses(n, speed, yaw_rate, dt=0.1):
    poses, P = [], np.eye(4)
    for _ in range(n):
        poses.append(P.copy())
        step = make_pose(rot_z(yaw_rate * dt), [speed * dt * np.cos(yaw_rate * dt / 2), speed * dt * np.sin(yaw_rate * dt / 2), 0])
        P = P @ step
    return np.stack(poses)


@pytest.mark.parametrize("translation", ["doppler", "free"])
def test_radar_odometry_recovers_a_known_trajectory(translation):
    rng = np.random.default_rng(6)
    world = structured_world(rng)
    speed, yaw_rate = 8.0, np.deg2rad(6.0)  # 8 m/s, 6 deg/s
    poses = constant_turn_poses(15, speed, yaw_rate)
    vel = [np.array([speed, 0.0, 0.0])] * len(poses)  # sensor-frame velocity of a constant turn, no slip
    frames = sensor_frames(world, poses, rng, velocities=vel, span=SPAN)
    odo = RadarOdometry(span_mps=SPAN, registration=RegistrationParams(translation=translation, voxel_m=0.3))
    est = []
    for k, (xyz, d) in enumerate(frames):
        fr = odo.process(xyz, d, 0.1 * k)
        est.append(fr.pose)
        if k:
            assert fr.registered, fr.status
        np.testing.assert_allclose(fr.velocity_mps, vel[k], atol=0.02)
    err, _ = ate(np.stack(est), poses)
    assert err < (0.02 if translation == "doppler" else 0.05)


def test_radar_odometry_without_doppler_falls_back_to_small_gicp():
    rng = np.random.default_rng(7)
    world = structured_world(rng)
    poses = constant_turn_poses(8, 5.0, np.deg2rad(4.0))
    frames = sensor_frames(world, poses, rng, with_doppler=False, velocities=[np.zeros(3)] * 8)
    odo = RadarOdometry(span_mps=SPAN, registration=RegistrationParams(voxel_m=0.3))
    with pytest.raises(DataFormatError, match="all NaN"):
        odo.process(*frames[0], 0.0)
    # no Doppler estimate (fewer static points than required): small_gicp's free GICP carries the pose
    odo = RadarOdometry(span_mps=SPAN, doppler=DopplerParams(min_inliers=10**6),
                        registration=RegistrationParams(voxel_m=0.3))
    est = []
    for k, (xyz, _) in enumerate(frames):
        fr = odo.process(xyz, np.zeros(len(xyz)), 0.1 * k)
        assert not fr.ego.ok and (fr.registered or k == 0), fr.status
        est.append(fr.pose)
    assert ate(np.stack(est), poses)[0] < 0.05


def test_empty_frames_are_failed_registrations_not_errors():
    odo = RadarOdometry(span_mps=SPAN)
    first = odo.process(np.zeros((0, 3)), np.zeros(0), 0.0)
    second = odo.process(np.zeros((0, 3)), np.zeros(0), 0.1)
    assert first.status == "first" and not second.registered and second.status == "too few points"
    np.testing.assert_allclose(second.pose, np.eye(4))
    with pytest.raises(ValueError, match="does not follow"):
        odo.process(np.zeros((0, 3)), np.zeros(0), 0.1)


# ------------------------------------------------------------------------------- trajectory metrics
def straight(n, step=1.0):
    return np.stack([make_pose(None, [i * step, 0.0, 0.0]) for i in range(n)])


def test_ate_hand_made_pair_collinear_reference():
    # offsets (+a, -a, -a, +a) in z: zero mean and uncorrelated with x, so the best alignment is the
    # identity and the ATE is exactly a (evo's Umeyama refuses this collinear reference)
    ref = straight(4)
    est = ref.copy()
    a = 0.3
    est[:, 2, 3] = [a, -a, -a, a]
    err, aligned = ate(est, ref)
    assert err == pytest.approx(a, abs=1e-12)
    # (any roll about the line is equally good: every aligned position stays a from its reference)
    np.testing.assert_allclose(np.linalg.norm(aligned[:, :3, 3] - ref[:, :3, 3], axis=1), a, atol=1e-12)


def test_ate_is_zero_for_a_rigidly_moved_copy_and_alignment_inverts_it():
    rng = np.random.default_rng(8)
    ref = constant_turn_poses(30, 6.0, np.deg2rad(20))
    ref[:, 2, 3] = rng.normal(0, 0.2, 30)
    G = make_pose(rot_z(0.7) @ rot_x(0.1), [5.0, -2.0, 1.0])
    est = G @ ref
    err, aligned = ate(est, ref)
    assert err < 1e-9
    np.testing.assert_allclose(align_se3(est[:, :3, 3], ref[:, :3, 3]), invert(G), atol=1e-9)
    np.testing.assert_allclose(aligned, ref, atol=1e-9)


def test_rpe_kitti_hand_made_pairs():
    ref = straight(11)  # 10 m at 1 m/frame
    assert path_length(ref)[-1] == pytest.approx(10.0)
    scaled = straight(11, 1.1)  # 10 % too long
    r = rpe_kitti(scaled, ref, [5.0])
    assert r["segments"] == 6  # first frames 0..5 reach 5 m
    assert r["translation_pct"] == pytest.approx(10.0, abs=1e-9)
    assert r["rotation_deg_per_100m"] == pytest.approx(0.0, abs=1e-6)
    # extra yaw of θ per frame at the same positions: rotation error θ per metre
    theta = np.deg2rad(0.2)
    turned = ref.copy()
    turned[:, :3, :3] = np.stack([rot_z(i * theta) for i in range(11)])
    r = rpe_kitti(turned, ref, [2.0, 5.0])
    assert r["rotation_deg_per_100m"] == pytest.approx(100 * 0.2, rel=1e-9)
    assert r["per_length"][2.0]["segments"] == 9
    assert np.isnan(rpe_kitti(ref, ref, [50.0])["translation_pct"])
    # lengths: KITTI's when they fit, else quarters of the path
    assert rpe_lengths(ref) == [2.5, 5.0, 7.5]
    assert rpe_lengths(straight(301)) == [100.0, 200.0, 300.0]
    assert rpe_lengths(ref, [3]) == [3.0]


def test_velocity_from_poses_and_velocity_error():
    poses = constant_turn_poses(20, 5.0, np.deg2rad(10))
    v = velocities_from_poses(np.arange(20) * 0.1, poses)
    np.testing.assert_allclose(v[1:-1, 0], 5.0, atol=2e-3)
    np.testing.assert_allclose(v[1:-1, 1], 0.0, atol=5e-3)
    e = velocity_error(np.array([[1.0, 0, 0], [2.0, 0, 0], [np.nan, 0, 0]]), np.array([[1.0, 0, 0], [1.0, 1.0, 0], [0, 0, 0]]))
    assert e["frames"] == 2
    assert e["rmse_mps"] == pytest.approx(np.sqrt((0 + 2) / 2))
    assert e["mean_speed_error_mps"] == pytest.approx((0 + abs(2 - np.sqrt(2))) / 2)


def test_tum_round_trip_and_bad_files(tmp_path):
    poses = constant_turn_poses(5, 3.0, 0.5)
    poses[:, :3, :3] = poses[:, :3, :3] @ rot_x(0.2)
    path = write_tum(tmp_path / "a.tum", np.arange(5) * 0.1, poses)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("#") and len(lines[1].split()) == 8
    t, back = read_tum(path)
    np.testing.assert_allclose(t, np.arange(5) * 0.1)
    np.testing.assert_allclose(back, poses, atol=1e-8)
    bad = tmp_path / "bad.tum"
    bad.write_text("0 1 2 3\n")
    with pytest.raises(DataFormatError, match=r"bad\.tum: line 1"):
        read_tum(bad)


# ------------------------------------------------------------------ repeated per-cell Doppler (sub-cell outputs)
def random_cells(grid, rng, n, *, min_range_bin=0, elevation=None):
    """The distinct native cells (M, 3) among ``n`` random draws: range bins from ``min_range_bin``, elevation rows
    in ``elevation`` (``(start, stop)``, default every row), every azimuth."""
    R, E, A = grid.spatial_shape
    e0, e1 = elevation or (0, E)
    return np.unique(np.c_[rng.integers(min_range_bin, R, n), rng.integers(e0, e1, n), rng.integers(0, A, n)], axis=0)


def subcell_cloud(grid, cells, rng, *, per_cell=(1, 8), lower_only=False):
    """Points on ``grid.upsampled(2)`` sub-cells of native ``cells`` (M, 3), each native cell's Doppler shared by
    its sub-cells (as DenserRadar's points). ``lower_only``: only sub-cells of the lower elevation half."""
    fine = grid.upsampled(2)
    offsets = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    lower = offsets[:, 1] == (0 if fine.elevation_deg[0] < fine.elevation_deg[-1] else 1)
    pts, owner = [], []
    for m, c in enumerate(cells):
        pool = offsets[lower] if lower_only else offsets
        k = rng.integers(per_cell[0], min(per_cell[1], len(pool)) + 1)
        pick = pool[rng.choice(len(pool), k, replace=False)]
        pts.append(fine.index_to_cartesian(2 * c + pick))
        owner.append(np.full(k, m))
    return np.concatenate(pts), np.concatenate(owner)


def test_collapse_cell_repeats_by_hand():
    grid = RadarGrid.mini()
    fine = grid.upsampled(2)
    a, b = np.array([10, 5, 20]), np.array([30, 8, 7])
    xyz = np.concatenate([fine.index_to_cartesian(2 * a + np.array([[0, 0, 0], [1, 0, 1], [0, 1, 1]])),
                          fine.index_to_cartesian((2 * b)[None]), [[0.0, 0.0, 0.0]]])  # last: outside the grid
    dop = np.array([0.3, 0.3, 0.3, -1.2, 0.7])
    out_xyz, out_dop, inverse = collapse_cell_repeats(xyz, dop, grid)
    assert len(out_dop) == 3  # cell a once, cell b once, the outside point as it was
    np.testing.assert_array_equal(inverse[:3], inverse[0])
    assert len(set(inverse.tolist())) == 3
    np.testing.assert_allclose(out_xyz[inverse[0]], grid.index_to_cartesian(a[None].astype(float))[0], atol=1e-12)
    np.testing.assert_allclose(out_xyz[inverse[3]], grid.index_to_cartesian(b[None].astype(float))[0], atol=1e-12)
    np.testing.assert_allclose(out_xyz[inverse[4]], [0.0, 0.0, 0.0])
    assert out_dop[inverse[0]] == 0.3 and out_dop[inverse[3]] == -1.2 and out_dop[inverse[4]] == 0.7
    # a value that varies inside a cell (a resampled Cartesian column) or no repeat at all: left alone
    assert collapse_cell_repeats(xyz, np.array([0.3, 0.31, 0.3, -1.2, 0.7]), grid) is None
    assert collapse_cell_repeats(xyz[2:], dop[2:], grid) is None


def test_collapse_cell_repeats_matches_a_naive_grouping():
    grid = RadarGrid.mini()
    rng = np.random.default_rng(4)
    cells = random_cells(grid, rng, 300, min_range_bin=5)
    xyz, owner = subcell_cloud(grid, cells, rng)
    dop = rng.uniform(-1.9, 1.9, len(cells))[owner]
    out_xyz, out_dop, inverse = collapse_cell_repeats(xyz, dop, grid)
    groups = {}
    for i, p in enumerate(xyz):  # naive: nearest native cell centre by brute force over the cells used
        d = np.linalg.norm(grid.index_to_cartesian(cells.astype(float)) - p, axis=1)
        groups.setdefault(int(np.argmin(d)), []).append(i)
    assert len(out_dop) == len(groups) == len(cells)
    for m, members in groups.items():
        rows = set(inverse[members].tolist())
        assert len(rows) == 1
        row = rows.pop()
        np.testing.assert_allclose(out_xyz[row], grid.index_to_cartesian(cells[m][None].astype(float))[0], atol=1e-9)
        assert out_dop[row] == dop[members[0]]


def test_ego_velocity_on_sub_cells_unbiased_and_calibrated_only_when_repeats_collapse():
    # A static world seen on native cells; each cell's Doppler = -u_centre . v + noise, given to the
    # cell's sub-cells in the lower elevation half only (a biased selection). Counting every sub-cell at
    # its own position tilts the directions by a quarter cell (0.5 deg) and biases vz by ~ v_x * 0.5 deg;
    # one measurement per cell at its centre is unbiased and its covariance is calibrated (NEES ~ 3).
    grid = RadarGrid.mini()
    rng = np.random.default_rng(8)
    v = np.array([10.0, 0.3, 0.0])
    sigma = 0.03
    errs = {True: [], False: []}
    nees = {True: [], False: []}
    for _ in range(30):
        cells = random_cells(grid, rng, 700, min_range_bin=8)
        centres = grid.index_to_cartesian(cells.astype(float))
        u = centres / np.linalg.norm(centres, axis=1, keepdims=True)
        cell_dop = wrap(-u @ v + rng.normal(0, sigma, len(cells)), SPAN)
        xyz, owner = subcell_cloud(grid, cells, rng, lower_only=True)
        for collapse in (True, False):
            e = estimate_ego_velocity(xyz, cell_dop[owner], span_mps=SPAN, prior_mps=v + 0.2,
                                      grid=grid if collapse else None)
            assert e.ok
            err = e.velocity_mps - v
            errs[collapse].append(err)
            nees[collapse].append(err @ np.linalg.solve(e.covariance, err))
            assert e.inliers.shape == (len(xyz),) and e.inliers.mean() > 0.95
            if collapse:
                assert e.num_independent_inliers <= len(cells) < e.num_inliers
    on, off = np.array(errs[True]), np.array(errs[False])
    assert abs(on[:, 2].mean()) < 3 * on[:, 2].std() / np.sqrt(len(on)) + 0.005  # no vertical bias
    assert abs(off[:, 2].mean()) > 0.04  # ~ 10 m/s * 0.5 deg = 0.087 m/s, minus the elevation spread's pull
    assert np.sqrt(np.mean(np.sum(on ** 2, 1))) < 0.5 * np.sqrt(np.mean(np.sum(off ** 2, 1)))
    assert 1.5 < np.mean(nees[True]) < 7.0  # chi-square with 3 DOF has mean 3 (4.6 here: the Cauchy weights)
    assert np.mean(nees[False]) > 10 * np.mean(nees[True])  # 116: bias plus a covariance shrunk by the repeats


# ------------------------------------------------------- one vote per native cell (a Doppler column that varies in it)
def test_cell_repeat_weights_by_hand():
    grid = RadarGrid.mini()
    fine = grid.upsampled(2)
    a, b = np.array([10, 5, 20]), np.array([30, 8, 7])
    xyz = np.concatenate([fine.index_to_cartesian(2 * a + np.array([[0, 0, 0], [1, 0, 1], [0, 1, 1], [1, 1, 0]])),
                          fine.index_to_cartesian((2 * b)[None]), [[0.0, 0.0, 0.0]]])  # last: outside the grid
    dop = np.array([0.3, 0.31, 0.29, np.nan, -1.2, 0.7])  # the 4th point of cell a has no Doppler: not a vote
    np.testing.assert_allclose(cell_repeat_weights(xyz, dop, grid), [1 / 3, 1 / 3, 1 / 3, 1, 1, 1])
    assert cell_repeat_weights(xyz[3:], dop[3:], grid) is None  # no native cell holds two measurements
    assert cell_repeat_weights(xyz, np.full(len(dop), np.nan), grid) is None


def resampled_mover_frame(grid, rng, v, *, static_cells=150, mover_cells=30, per_cell=8, mover_radial_mps=2.9):
    """A first frame: ``static_cells`` native cells over the field of view, one point each, Doppler of the ego
    velocity ``v``; a compact mover (40-48 m, |az| < 6 deg) of ``mover_cells`` cells, each resampled into
    ``per_cell`` points whose Doppler varies inside the cell (a Cartesian cube CFAR's), ``mover_radial_mps``
    faster than the static world's. Returns (xyz, wrapped Doppler, is_mover)."""
    fine = grid.upsampled(2)
    E = grid.spatial_shape[1]
    static = random_cells(grid, rng, 4 * static_cells, min_range_bin=6, elevation=(2, E - 2))
    static = static[rng.choice(len(static), static_cells, replace=False)]
    ranges, azimuths = np.flatnonzero((grid.range_m > 40) & (grid.range_m < 48)), np.flatnonzero(
        np.abs(grid.azimuth_deg) < 6)
    mover = np.array([[r, e, a] for r in ranges for e in (E // 2 - 1, E // 2) for a in azimuths])
    mover = mover[rng.choice(len(mover), mover_cells, replace=False)]
    offsets = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    xyz = np.concatenate([grid.index_to_cartesian(static.astype(float))]
                         + [fine.index_to_cartesian(2 * c + offsets[:per_cell]) for c in mover])
    is_mover = np.r_[np.zeros(len(static), bool), np.ones(len(mover) * per_cell, bool)]
    d = radial(xyz, v) + rng.normal(0, 0.03, len(xyz)) + np.where(is_mover, mover_radial_mps, 0.0)
    return xyz, wrap(d, grid.doppler_span_mps), is_mover


def test_native_cell_votes_keep_a_resampled_mover_from_outvoting_the_static_world():
    # The failure measured on the fair heavy-snow world (benchmarks/odometry.md): a bright mover resampled into
    # many points outnumbers the static world (240 points against 150) though it holds 30 native cells. Counting
    # points, the first frame's search and RANSAC take the mover's consensus; one vote per native cell, the truth.
    grid = RadarGrid.mini()
    v = np.array([1.83, 0.0, 0.0])
    for seed in range(5):
        xyz, dop, is_mover = resampled_mover_frame(grid, np.random.default_rng(seed), v)
        old = estimate_ego_velocity(xyz, dop, span_mps=grid.doppler_span_mps, grid=grid,
                                    params=DopplerParams(cell_weights=False))
        new = estimate_ego_velocity(xyz, dop, span_mps=grid.doppler_span_mps, grid=grid)
        assert old.ok and np.linalg.norm(old.velocity_mps - v) > 0.5  # the mover's consensus (or an alias of it)
        assert new.ok and np.linalg.norm(new.velocity_mps - v) < 0.1
        assert new.inliers[~is_mover].mean() > 0.9 and new.inliers[is_mover].mean() < 0.1
        assert 140 <= new.num_independent_inliers <= 150 < new.num_inliers + 1  # static cells counted once each
        # the same frame with every mover cell seen once: both estimators agree with the truth
        one = ~is_mover | ((np.arange(len(xyz)) - np.flatnonzero(is_mover)[0]) % 8 == 0)
        for weights in (False, True):
            e = estimate_ego_velocity(xyz[one], dop[one], span_mps=grid.doppler_span_mps, grid=grid,
                                      params=DopplerParams(cell_weights=weights))
            assert np.linalg.norm(e.velocity_mps - v) < 0.1


def test_native_cell_votes_change_nothing_without_repeats():
    # one point per native cell (a polar CFAR's cloud): the weighted estimator is the unweighted one, bit for bit
    grid = RadarGrid.mini()
    rng = np.random.default_rng(3)
    cells = random_cells(grid, rng, 500, min_range_bin=6)
    xyz = grid.index_to_cartesian(cells.astype(float))
    v = np.array([6.0, 0.4, 0.0])
    dop = wrap(radial(xyz, v) + rng.normal(0, 0.05, len(xyz)), grid.doppler_span_mps)
    dop[:40] = rng.uniform(-1.9, 1.6, 40)  # movers
    for prior in (None, v + 0.3):
        a = estimate_ego_velocity(xyz, dop, span_mps=grid.doppler_span_mps, grid=grid, prior_mps=prior,
                                  params=DopplerParams(cell_weights=False))
        b = estimate_ego_velocity(xyz, dop, span_mps=grid.doppler_span_mps, grid=grid, prior_mps=prior)
        np.testing.assert_array_equal(a.velocity_mps, b.velocity_mps)
        np.testing.assert_array_equal(a.covariance, b.covariance)
        np.testing.assert_array_equal(a.inliers, b.inliers)
        assert np.linalg.norm(b.velocity_mps - v) < 0.05


def test_every_cell_repeated_k_times_is_the_cloud_of_one_point_each():
    # k resampled copies of every native cell's measurement are one measurement each: the same inliers, the same
    # velocity (a least-squares fit is unchanged by replicating every row k times) and the same covariance (the
    # residual variance and the normal matrix both grow k times; the degrees of freedom count native cells)
    grid = RadarGrid.mini()
    rng = np.random.default_rng(5)
    cells = random_cells(grid, rng, 300, min_range_bin=6)
    xyz = grid.index_to_cartesian(cells.astype(float))
    v = np.array([1.2, -0.2, 0.05])
    dop = radial(xyz, v) + rng.normal(0, 0.04, len(xyz))
    dop[:25] += 1.0  # movers
    k = 4
    xyz_k, dop_k = np.repeat(xyz, k, axis=0), np.repeat(dop, k)
    dop_k[::k] += 1e-12  # the column varies inside each cell: weighted, not collapsed
    p = DopplerParams(ransac_points=5000)  # every point scored (no random subset to differ)
    one = estimate_ego_velocity(xyz, dop, grid=grid, params=p)
    many = estimate_ego_velocity(xyz_k, dop_k, grid=grid, params=p)
    np.testing.assert_array_equal(many.inliers.reshape(-1, k).all(1), one.inliers)
    np.testing.assert_allclose(many.velocity_mps, one.velocity_mps, atol=1e-9)
    np.testing.assert_allclose(many.covariance, one.covariance, rtol=1e-6)
    assert many.num_independent_inliers == one.num_inliers and many.num_inliers == k * one.num_inliers
    # counted per point instead, the covariance shrinks by the repetition factor
    naive = estimate_ego_velocity(xyz_k, dop_k, grid=grid, params=DopplerParams(ransac_points=5000, cell_weights=False))
    np.testing.assert_allclose(naive.velocity_mps, one.velocity_mps, atol=1e-9)
    assert np.trace(naive.covariance) < 0.3 * np.trace(one.covariance)
