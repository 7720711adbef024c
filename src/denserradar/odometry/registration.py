"""Radar odometry: Doppler ego-velocity + registration of the static points, frame by frame.

For every frame ``k`` (points in the radar frame, time ``t_k``):

1. Ego-velocity ``v_k`` from the Doppler column (:func:`~denserradar.odometry.doppler.estimate_ego_velocity`),
   unwrapped against ``v_{k-1}``; its inlier mask is the *static* set. Movers, ghosts and Doppler
   outliers are dropped before registration.
2. Motion prediction ``T_pred = T_{k-1,k}`` (maps frame-``k`` points into frame ``k-1``): the rotation of
   the previous step (constant turn rate: a single radar's Doppler does not observe rotation) and the
   translation ``½ (v_{k-1} + R v_k) Δt`` (trapezoid rule) from the Doppler velocities; the previous
   step's translation where Doppler failed.
3. Registration of the static points onto a target — the previous frame (``target="scan"``) or a local
   map of the last ``map_frames`` frames' static points in the odometry world (``target="map"``) —
   with one of two solvers:

   * ``translation="doppler"`` (default): the translation is *fixed* to the Doppler prediction and only
     the rotation is estimated (``dof="yaw"`` or ``"rotation"``, 3 DOF), by Gauss-Newton on nearest-
     neighbour point-to-point residuals with a Cauchy kernel; the translation is then recomputed with
     the new rotation and the rotation refined once more. Why: on the development worlds the Doppler
     displacement is accurate to ~3 mm per frame while a free 6-DOF GICP on the radar clouds is off by
     ~0.25 m (the whole step): radar points sit on the sensor-fixed polar cell lattice, so consecutive
     clouds match best at zero motion (``benchmarks/odometry.md``).
   * ``translation="free"``: small_gicp GICP, all 6 DOF, initialised at ``T_pred``; rejected when its
     translation leaves the Doppler prediction by more than ``gate_m``.

   Without a Doppler estimate (too few static points), the free small_gicp registration is used.
4. Gates: a registration matching fewer than ``min_inlier_share`` of the source points, or turning more
   than ``gate_deg`` away from the prediction, is *rejected* (a failed registration, counted); the pose
   then follows ``T_pred``.

Poses ``P_k`` map radar frame ``k`` into the odometry world (``P_0`` = identity).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from denserradar.geometry.se3 import invert
from denserradar.odometry.doppler import DopplerParams, EgoVelocity, estimate_ego_velocity


@dataclass(frozen=True)
class RegistrationParams:
    """Settings of :class:`RadarOdometry`'s registration.

    Attributes:
        translation: ``"doppler"`` (translation from Doppler, rotation registered) or ``"free"`` (6-DOF GICP).
        dof: rotation degrees of freedom of the ``doppler`` solver: ``"yaw"`` or ``"rotation"`` (3).
        target: ``"map"`` (scan to local map) or ``"scan"`` (scan to the previous scan).
        voxel_m: downsampling of each frame's static points and of the map (m).
        max_correspondence_m: nearest neighbours farther than this are not matched (m).
        kernel_m: Cauchy kernel scale of the ``doppler`` solver (m).
        covariance_neighbours: neighbours of each point's covariance (GICP).
        max_iterations: iterations per registration.
        map_frames: frames in the local map.
        min_points: fewer static points than this = no registration (the prediction is used).
        min_inlier_share: registrations matching fewer than this share of the source points are rejected.
        gate_m: largest distance of a free registration's translation from the Doppler prediction (m).
        gate_deg: largest rotation away from the predicted rotation (deg).
        threads: small_gicp threads.
    """

    translation: Literal["doppler", "free"] = "doppler"
    dof: Literal["yaw", "rotation"] = "yaw"
    target: Literal["map", "scan"] = "map"
    voxel_m: float = 0.5
    max_correspondence_m: float = 1.0
    kernel_m: float = 0.5
    covariance_neighbours: int = 10
    max_iterations: int = 20
    map_frames: int = 5
    min_points: int = 20
    min_inlier_share: float = 0.2
    gate_m: float = 0.5
    gate_deg: float = 3.0
    threads: int = 1

    def __post_init__(self):
        for name, allowed in (("translation", ("doppler", "free")), ("dof", ("yaw", "rotation")),
                              ("target", ("map", "scan"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if min(self.voxel_m, self.max_correspondence_m, self.kernel_m, self.gate_m, self.gate_deg) <= 0:
            raise ValueError("voxel_m, max_correspondence_m, kernel_m, gate_m and gate_deg must be > 0")
        if self.covariance_neighbours < 3 or self.max_iterations < 1 or self.map_frames < 1 or self.threads < 1:
            raise ValueError("covariance_neighbours >= 3, max_iterations, map_frames, threads >= 1 required")


def rotation_angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _exp_so3(w: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


def align_rotation(tree, target_xyz: np.ndarray, source_xyz: np.ndarray, R0: np.ndarray, translation: np.ndarray,
                   *, max_correspondence_m: float, kernel_m: float, iterations: int = 20, dof: str = "yaw"
                   ) -> tuple[np.ndarray, int]:
    """Rotation ``R`` minimising ``Σ ρ(|q_j - (R p_i + t)|)`` over nearest neighbours, ``t`` fixed.

    Gauss-Newton with a left perturbation ``R ← exp(ω) R`` (residual ``e = r + [p]× ω``); ``dof="yaw"``
    restricts ``ω`` to the z axis. ρ is the Cauchy kernel of scale ``kernel_m``.

    Args:
        tree: ``scipy.spatial.cKDTree`` of ``target_xyz`` ``(M, 3)``.
        source_xyz: ``(N, 3)`` points to rotate and translate.
        R0: ``(3, 3)`` initial rotation; translation ``(3,)``.

    Returns:
        ``(R (3, 3), matched points of the last iteration)``.
    """
    R = np.array(R0, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    matched = 0
    for _ in range(iterations):
        p = source_xyz @ R.T
        q = p + t
        d, j = tree.query(q, distance_upper_bound=max_correspondence_m)
        ok = np.isfinite(d)
        matched = int(ok.sum())
        if matched < 3:
            return R, matched
        r = target_xyz[j[ok]] - q[ok]
        P = p[ok]
        w = 1.0 / (1.0 + (d[ok] / kernel_m) ** 2)
        if dof == "yaw":
            a = np.stack([-P[:, 1], P[:, 0], np.zeros(len(P))], 1)  # e_z × p
            den = float(np.sum(w * np.einsum("ij,ij->i", a, a)))
            if den <= 0:
                return R, matched
            omega = np.array([0.0, 0.0, float(np.sum(w * np.einsum("ij,ij->i", a, r))) / den])
        else:
            # e = r + [p]x ω  →  ω = -(Σ w Jᵀ J)⁻¹ Σ w Jᵀ r with J = [p]x
            J = np.zeros((len(P), 3, 3))
            J[:, 0, 1], J[:, 0, 2] = -P[:, 2], P[:, 1]
            J[:, 1, 0], J[:, 1, 2] = P[:, 2], -P[:, 0]
            J[:, 2, 0], J[:, 2, 1] = -P[:, 1], P[:, 0]
            H = np.einsum("n,nki,nkj->ij", w, J, J)
            g = np.einsum("n,nki,nk->i", w, J, r)
            try:
                omega = -np.linalg.solve(H, g)
            except np.linalg.LinAlgError:
                return R, matched
        R = _exp_so3(omega) @ R
        if np.linalg.norm(omega) < 1e-7:
            break
    return R, matched


@dataclass
class FrameOdometry:
    """One processed frame.

    Attributes:
        pose: ``(4, 4)`` radar frame → odometry world.
        velocity_mps: ``(3,)`` radar velocity in its own frame (Doppler; the registration's displacement
            over Δt where Doppler failed; NaN for a first frame without Doppler).
        ego: the Doppler estimate.
        registered: the registration was run and accepted.
        status: ``"first"``, ``"ok"``, or why the prediction was used (``"too few points"``, ``"rejected:
            ..."``).
        points_used: static points registered (after downsampling).
    """

    pose: np.ndarray
    velocity_mps: np.ndarray
    ego: EgoVelocity
    registered: bool
    status: str
    points_used: int = 0


@dataclass
class RadarOdometry:
    """Stateful radar odometry over one sequence (see the module docstring).

    Args:
        span_mps: the Doppler span ``2 v_max`` of the radar (``None``: Doppler not aliased).
        doppler: ego-velocity settings.
        registration: registration settings.
        grid: the native radar grid: Doppler values repeated over a native cell's points count once, at
            the cell's centre (:func:`~denserradar.odometry.doppler.collapse_cell_repeats`); ``None``: every
            point is a measurement.
    """

    span_mps: float | None = None
    doppler: DopplerParams = field(default_factory=DopplerParams)
    registration: RegistrationParams = field(default_factory=RegistrationParams)
    grid: object | None = None  # RadarGrid

    def __post_init__(self):
        self.reset()

    def reset(self) -> None:
        self._pose = np.eye(4)
        self._delta = np.eye(4)
        self._time: float | None = None
        self._ego: EgoVelocity | None = None
        n = 1 if self.registration.target == "scan" else self.registration.map_frames
        self._map: deque[np.ndarray] = deque(maxlen=n)  # world-frame static points of recent frames

    # ------------------------------------------------------------------ pieces
    def _downsample(self, xyz: np.ndarray) -> np.ndarray:
        import small_gicp

        if len(xyz) == 0:
            return np.zeros((0, 3))
        cloud = small_gicp.voxelgrid_sampling(small_gicp.PointCloud(np.asarray(xyz, dtype=np.float64)),
                                              self.registration.voxel_m)
        return np.asarray(cloud.points())[:, :3].copy()

    def _target_world(self) -> np.ndarray:
        pts = np.concatenate(list(self._map)) if self._map else np.zeros((0, 3))
        return self._downsample(pts) if len(self._map) > 1 else pts

    def _translation(self, ego: EgoVelocity, R: np.ndarray, dt: float) -> np.ndarray | None:
        """Doppler displacement of the step in frame ``k-1`` (trapezoid rule), None without Doppler."""
        prev_ok = self._ego is not None and self._ego.ok
        if ego.ok and prev_ok:
            return 0.5 * (self._ego.velocity_mps + R @ ego.velocity_mps) * dt
        if ego.ok:
            return R @ ego.velocity_mps * dt
        if prev_ok:
            return self._ego.velocity_mps * dt
        return None

    def _register_free(self, target_world: np.ndarray, source: np.ndarray, pred: np.ndarray):
        """small_gicp GICP of ``source`` (frame k) onto the target (world); returns (delta, matched)."""
        import small_gicp

        r = self.registration
        tgt = small_gicp.PointCloud(target_world)
        tree = small_gicp.KdTree(tgt, num_threads=r.threads)
        small_gicp.estimate_covariances(tgt, tree, num_neighbors=r.covariance_neighbours, num_threads=r.threads)
        src = small_gicp.PointCloud(source)
        small_gicp.estimate_covariances(src, num_neighbors=r.covariance_neighbours, num_threads=r.threads)
        res = small_gicp.align(tgt, src, tree, init_T_target_source=self._pose @ pred, registration_type="GICP",
                               max_correspondence_distance=r.max_correspondence_m, num_threads=r.threads,
                               max_iterations=r.max_iterations)
        return invert(self._pose) @ np.asarray(res.T_target_source), int(res.num_inliers)

    def _register_doppler(self, target_world: np.ndarray, source: np.ndarray, pred: np.ndarray, ego, dt):
        """Rotation registered with the Doppler translation fixed; returns (delta, matched)."""
        from denserradar.geometry.kdtree import kd_tree

        r = self.registration
        # the target in frame k-1 coordinates, so the unknowns are the step's rotation only
        target = (target_world - self._pose[:3, 3]) @ self._pose[:3, :3]
        tree = kd_tree(target)
        R = pred[:3, :3]
        matched = 0
        for _ in range(2):  # the Doppler translation depends on the step's rotation: refine once
            t = self._translation(ego, R, dt)
            R, matched = align_rotation(tree, target, source, R, t, max_correspondence_m=r.max_correspondence_m,
                                        kernel_m=r.kernel_m, iterations=r.max_iterations, dof=r.dof)
        delta = np.eye(4)
        delta[:3, :3] = R
        delta[:3, 3] = self._translation(ego, R, dt)
        return delta, matched

    # ------------------------------------------------------------------ one frame
    def process(self, xyz: np.ndarray, doppler_mps: np.ndarray, time_s: float, *,
                source: str | None = None) -> FrameOdometry:
        """Process the next frame: ``xyz`` ``(N, 3)`` radar frame (m), ``doppler_mps`` ``(N,)``, ``time_s``."""
        r = self.registration
        prev_n = self._ego.num_independent_inliers if self._ego is not None and self._ego.ok else None
        prior = self._ego.velocity_mps if prev_n else None
        change = None
        if prior is not None and self.doppler.max_accel_mps2 is not None and self._time is not None:
            change = self.doppler.max_accel_mps2 * max(float(time_s) - self._time, 0.0) + self.doppler.accel_slack_mps
        ego = estimate_ego_velocity(xyz, doppler_mps, span_mps=self.span_mps, prior_mps=prior,
                                    params=self.doppler, expected_inliers=prev_n, source=source, grid=self.grid,
                                    max_change_mps=change)
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        static = xyz[ego.inliers] if ego.ok else xyz[np.all(np.isfinite(xyz), axis=1)]
        static = self._downsample(static)
        n_used = len(static)

        if self._time is None:  # first frame: the world origin
            self._time, self._ego = float(time_s), ego
            if n_used:
                self._map.append(static.copy())
            return FrameOdometry(self._pose.copy(), ego.velocity_mps.copy(), ego, False, "first", n_used)

        dt = float(time_s) - self._time
        if not dt > 0:
            raise ValueError(f"{source or 'frame'}: time {time_s} s does not follow the previous frame's "
                             f"{self._time} s")
        pred = np.eye(4)
        pred[:3, :3] = self._delta[:3, :3]
        t_dop = self._translation(ego, pred[:3, :3], dt)
        pred[:3, 3] = t_dop if t_dop is not None else self._delta[:3, 3]
        delta, registered, status = pred, False, "too few points"
        target = self._target_world()
        if n_used >= r.min_points and len(target) >= r.min_points:
            if r.translation == "doppler" and t_dop is not None:
                cand, matched = self._register_doppler(target, static, pred, ego, dt)
            else:
                cand, matched = self._register_free(target, static, pred)
            share = matched / n_used
            turn = rotation_angle_deg(pred[:3, :3].T @ cand[:3, :3])
            jump = float(np.linalg.norm(cand[:3, 3] - pred[:3, 3]))
            if share < r.min_inlier_share:
                status = f"rejected: {share:.0%} matched"
            elif turn > r.gate_deg:
                status = f"rejected: turns {turn:.1f} deg from the prediction"
            elif t_dop is not None and jump > r.gate_m:
                status = f"rejected: {jump:.2f} m from the Doppler prediction"
            else:
                delta, registered, status = cand, True, "ok"
        self._pose = self._pose @ delta
        self._delta = delta
        if n_used:
            self._map.append(static @ self._pose[:3, :3].T + self._pose[:3, 3])
        vel = ego.velocity_mps.copy() if ego.ok else delta[:3, :3].T @ delta[:3, 3] / dt
        self._time = float(time_s)
        if ego.ok:
            self._ego = ego
        return FrameOdometry(self._pose.copy(), vel, ego, registered, status, n_used)


__all__ = ["FrameOdometry", "RadarOdometry", "RegistrationParams", "align_rotation", "rotation_angle_deg"]
