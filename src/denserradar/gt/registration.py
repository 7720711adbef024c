"""Scan-to-local-map point-to-plane ICP with a constant-velocity motion prior (the ``map-icp`` odometry).

One scan at a time (:class:`MapIcpOdometry`):

1. **Prediction** — constant velocity: ``P̂_k = P_{k-1} (P_{k-2}⁻¹ P_{k-1})``.
2. **Scan-to-local-map registration** — the scan's static points (movers removed by the boxes, ground kept:
   it pins z, roll and pitch), averaged on a voxel grid, are registered point-to-plane against a local map:
   the last ``map_scans`` registered scans in the world frame, each on a finer grid with the normals of its
   ``k`` nearest neighbours. Neighbourhoods that are lines (a scan ring) or span surfaces get no normal
   (:func:`plane_normals`). Gauss–Newton on ``T ← T · Exp(δ)``, ``δ = (ω, v)`` in the scan's frame.
3. **Robust kernel** — Geman–McClure on the residual: ``w = (κ² / (κ² + r²))²``.
4. **Adaptive correspondence gate** — as KISS-ICP (Vizzo et al. 2023): ``σ`` is the RMS of the model
   deviations ``|Δt| + 2 r_max sin(|Δθ| / 2)`` between the prediction and the registered pose over the
   frames that moved; the gate is ``3σ`` (``initial_gate_m`` until the first motion, clipped below at
   ``min_gate_m``) and ``κ = gate / 9`` (KISS-ICP's σ/3).
5. **Degeneracy** — the geometric Hessian ``JᵀJ`` (rotation scaled by ``lever_arm_m`` so that its units
   match the translation's) is eigen-decomposed every iteration; directions whose eigenvalue is below
   ``degeneracy_ratio · λ_max`` are not updated, so the motion prior (the prediction) stays in charge
   along them (solution remapping, Zhang, Kaess & Singh 2016).

Nearest neighbours come from ``scipy.spatial.cKDTree`` (built unbalanced:
:func:`~denserradar.geometry.kdtree.kd_tree`); the arithmetic is vectorised numpy.
Per-scan diagnostics (inlier ratio, RMS residual, degenerate directions, gate) are kept in
``diagnostics`` for the quality gates (:mod:`denserradar.gt.quality`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from denserradar.geometry.kdtree import kd_tree
from denserradar.geometry.se3 import invert, nearest_rigid


def se3_exp_approx(delta: np.ndarray) -> np.ndarray:
    """4 × 4 ``[[Exp(ω), v], [0, 1]]`` of ``δ = (ω, v)`` (rad, m): the update the Jacobians are taken for."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(delta[:3]).as_matrix()
    T[:3, 3] = delta[3:]
    return T


def voxel_downsample(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """``(M, 3)`` float64: the mean of the points in every ``voxel_m`` cube (all points when ``voxel_m <= 0``)."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if voxel_m <= 0 or xyz.shape[0] == 0:
        return xyz.copy()
    keys = np.floor(xyz / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    lin = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inv, counts = np.unique(lin, return_inverse=True, return_counts=True)
    out = np.stack([np.bincount(inv, weights=xyz[:, i], minlength=counts.size) for i in range(3)], axis=1)
    return out / counts[:, None]


@dataclass
class RegistrationResult:
    """``T`` (4 × 4, source → target), inlier ratio (source points with a correspondence within the gate),
    RMS point-to-plane residual of the inliers (m), the number of degenerate directions of the last
    iteration, the smallest relative Hessian eigenvalue and the iterations run."""

    T: np.ndarray
    inlier_ratio: float
    rms_residual_m: float
    degenerate_directions: int
    min_eigen_ratio: float
    iterations: int


def plane_register(source: np.ndarray, target: np.ndarray, target_normals: np.ndarray, init: np.ndarray, *,
                   gate_m: float, target_tree: cKDTree | None = None, kernel_m: float | None = None,
                   max_iterations: int = 30, degeneracy_ratio: float = 0.0, lever_arm_m: float = 10.0,
                   threads: int = 1, tolerance: float = 1e-5) -> RegistrationResult:
    """Robust point-to-plane ICP of ``(N, 3)`` source points onto ``(M, 3)`` target points with unit normals
    (zero rows: no plane, unused), starting at ``init`` (see the module docstring).

    Residual ``r = nᵀ(m − T p)`` (m) of each source point's nearest target point within ``gate_m``;
    Geman–McClure scale ``kernel_m`` (default ``gate_m / 9``: KISS-ICP's σ/3 for a 3σ gate).
    ``degeneracy_ratio = 0`` disables the degeneracy handling."""
    src = np.asarray(source, dtype=np.float64)
    tgt = np.asarray(target, dtype=np.float64)
    nrm = np.asarray(target_normals, dtype=np.float64)
    tree = target_tree if target_tree is not None else kd_tree(tgt)
    T = np.array(init, dtype=np.float64)
    scale = np.array([1.0 / lever_arm_m] * 3 + [1.0] * 3)  # δ = scale · u, u in metres
    ratio, degenerate, min_ratio, it = 0.0, 0, 1.0, 0
    rms = float("nan")
    c2 = (gate_m / 9.0 if kernel_m is None else kernel_m) ** 2
    for it in range(1, max_iterations + 1):
        R, t = T[:3, :3], T[:3, 3]
        q = src @ R.T + t
        dist, j = tree.query(q, k=1, distance_upper_bound=gate_m, workers=threads)
        ok = np.isfinite(dist)
        ratio = float(ok.mean()) if len(ok) else 0.0
        if ok.sum() < 6:
            break
        j = j[ok]
        n = nrm[j]
        r = np.einsum("ni,ni->n", n, tgt[j] - q[ok])
        a = n @ R  # Rᵀ n per row
        J = np.concatenate([np.cross(a, src[ok]), -a], axis=1)  # ∂r/∂(ω, v)
        w = (c2 / (c2 + r * r)) ** 2  # Geman–McClure
        H = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r
        planar = np.any(n != 0, axis=1)
        rms = float(np.sqrt(np.mean(r[planar] ** 2))) if planar.any() else float("nan")
        # degeneracy from the geometry (unweighted: the kernel must not hide a direction that the
        # surfaces do constrain), in u units (δ = scale · u); the weighted step on the good subspace
        lam, V = np.linalg.eigh((J.T @ J) * scale[:, None] * scale[None, :])
        lam_max = max(float(lam[-1]), 1e-12)
        min_ratio = float(max(lam[0], 0.0) / lam_max)
        Vg = V[:, lam > max(degeneracy_ratio, 1e-12) * lam_max]
        degenerate = 6 - Vg.shape[1]
        Hg = Vg.T @ (H * scale[:, None] * scale[None, :]) @ Vg
        u = -(Vg @ np.linalg.solve(Hg + 1e-12 * np.eye(Hg.shape[0]), Vg.T @ (g * scale)))
        delta = scale * u
        T = T @ se3_exp_approx(delta)
        if np.linalg.norm(delta[:3]) < tolerance and np.linalg.norm(delta[3:]) < tolerance * 10:
            break
    return RegistrationResult(T, ratio, rms, degenerate, min_ratio, it)


def plane_normals(xyz: np.ndarray, neighbours: int = 10, *, radius_m: float = 1.0, min_line_ratio: float = 0.05,
                  max_flatness: float = 0.1) -> np.ndarray:
    """``(N, 3)`` unit normals: the smallest-eigenvalue direction of each point's ``neighbours`` nearest points;
    zero (no plane) where fewer than ``neighbours`` points lie within ``radius_m`` (sparse far returns: a
    wide neighbourhood mixes surfaces, e.g. a wall and the ground), where the neighbourhood is a line (``λ_mid < min_line_ratio · λ_max``) or not flat
    (``λ_min > max_flatness · λ_mid``).

    The line test matters: far from the sensor the nearest neighbours of a point often lie on its own scan
    ring, whose "normal" is any direction across the ring, radial included. Such rings move with the sensor,
    and fitting them pulls the registration towards zero motion (benchmarks/gt.md)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    n = xyz.shape[0]
    if n == 0:
        return np.zeros((0, 3))
    k = min(neighbours, n)
    dist, idx = kd_tree(xyz).query(xyz, k=k, distance_upper_bound=radius_m)
    dense = np.isfinite(dist.reshape(n, k)[:, -1])
    idx = np.where(np.isfinite(dist), idx, 0).reshape(n, k)
    nb = xyz[idx]
    d = nb - nb.mean(axis=1, keepdims=True)
    lam, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", d, d))
    planar = dense & (lam[:, 1] >= min_line_ratio * lam[:, 2]) & (lam[:, 0] <= max_flatness * lam[:, 1])
    return vec[:, :, 0] * planar[:, None]


class MapIcpOdometry:
    """Scan-to-local-map point-to-plane ICP odometry with a constant-velocity prior (see the module docstring).

    Args:
        voxel_m: source points are averaged on this grid before registration (m).
        map_voxel_m: each registered scan enters the local map averaged on this grid (m).
        map_scans: registered scans kept in the local map.
        max_range_m: points beyond this horizontal range are not used (m); also ``r_max`` of the gate.
        covariance_neighbours: neighbours of each point's covariance.
        initial_gate_m: correspondence gate before any motion was seen (m).
        min_gate_m: the adaptive gate never goes below this (m).
        min_motion_m: frames moving less do not update the gate's σ (m).
        degeneracy_ratio: relative Hessian eigenvalue below which a direction follows the prior.
        lever_arm_m: metres per radian when comparing rotation and translation eigenvalues.
        max_iterations: Gauss–Newton iterations per scan.
        threads: k-d tree query workers.
    """

    def __init__(self, *, voxel_m: float = 0.6, map_voxel_m: float = 0.3, map_scans: int = 10,
                 max_range_m: float = 80.0, covariance_neighbours: int = 10, initial_gate_m: float = 2.0,
                 min_gate_m: float = 0.3, min_motion_m: float = 0.1,
                 degeneracy_ratio: float = 1e-2, lever_arm_m: float = 10.0, max_iterations: int = 30,
                 threads: int = 1):
        if voxel_m <= 0 or map_voxel_m <= 0 or map_scans < 1 or max_range_m <= 0 or covariance_neighbours < 5:
            raise ValueError("invalid map-icp parameters: voxel sizes and max_range_m > 0, map_scans >= 1, "
                             "covariance_neighbours >= 5 required")
        if not (0 < min_gate_m <= initial_gate_m) or not 0 <= degeneracy_ratio < 1:
            raise ValueError("invalid map-icp parameters: 0 < min_gate_m <= initial_gate_m, "
                             "0 <= degeneracy_ratio < 1 required")
        self.voxel_m, self.map_voxel_m, self.map_scans = voxel_m, map_voxel_m, map_scans
        self.max_range_m, self.covariance_neighbours = max_range_m, covariance_neighbours
        self.initial_gate_m, self.min_gate_m, self.min_motion_m = initial_gate_m, min_gate_m, min_motion_m
        self.degeneracy_ratio, self.lever_arm_m = degeneracy_ratio, lever_arm_m
        self.max_iterations, self.threads = max_iterations, threads
        self.reset()

    def reset(self) -> None:
        self._map: deque = deque(maxlen=self.map_scans)  # (world points, world covariances)
        self._poses: list[np.ndarray] = []
        self._deviations: list[float] = []
        self.diagnostics: dict[int, dict] = {}

    def gate_m(self) -> float:
        """The current correspondence gate (m): 3σ of the model deviations, or the initial gate."""
        if not self._deviations:
            return self.initial_gate_m
        sigma = float(np.sqrt(np.mean(np.square(self._deviations))))
        return float(np.clip(3.0 * sigma, self.min_gate_m, self.initial_gate_m))

    def prediction(self) -> np.ndarray:
        if not self._poses:
            return np.eye(4)
        if len(self._poses) == 1:
            return self._poses[-1].copy()
        # projected: with the transpose as inverse this recursion amplifies rounding by 1 + √2 per scan
        # (a 40-scan sequence ended in a singular "rotation"; benchmarks/gt.md)
        return nearest_rigid(self._poses[-1] @ (invert(self._poses[-2]) @ self._poses[-1]))

    def prepare(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Source points (registration grid), map points and their normals (map grid), scan frame."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        xyz = xyz[np.hypot(xyz[:, 0], xyz[:, 1]) <= self.max_range_m]
        fine = voxel_downsample(xyz, self.map_voxel_m)
        return voxel_downsample(xyz, self.voxel_m), fine, plane_normals(fine, self.covariance_neighbours)

    def next_pose(self, lidar_index: int, *, static_xyz: np.ndarray, features=None) -> np.ndarray:
        """Pose of the next scan (LiDAR → world; the first scan is the world origin)."""
        src, fine, fine_normals = self.prepare(static_xyz)
        pred = self.prediction()
        diag = {"points": int(src.shape[0]), "gate_m": self.gate_m()}
        if self._map and src.shape[0] >= 6:
            tgt = np.concatenate([m[0] for m in self._map])
            tgt_normals = np.concatenate([m[1] for m in self._map])
            res = plane_register(src, tgt, tgt_normals, pred, gate_m=diag["gate_m"], max_iterations=self.max_iterations,
                                degeneracy_ratio=self.degeneracy_ratio, lever_arm_m=self.lever_arm_m,
                                threads=self.threads)
            pose = nearest_rigid(res.T)
            diag.update(inlier_ratio=res.inlier_ratio, rms_residual_m=res.rms_residual_m,
                        degenerate_directions=res.degenerate_directions, min_eigen_ratio=res.min_eigen_ratio,
                        iterations=res.iterations)
            dev = invert(pred) @ pose
            angle = float(np.linalg.norm(Rotation.from_matrix(dev[:3, :3]).as_rotvec()))
            if len(self._poses) >= 1:
                motion = np.linalg.norm((invert(self._poses[-1]) @ pose)[:3, 3])
                if motion >= self.min_motion_m and len(self._poses) >= 2:
                    self._deviations.append(float(np.linalg.norm(dev[:3, 3]) +
                                                  2 * self.max_range_m * np.sin(angle / 2)))
        else:
            pose = pred
        self._poses.append(pose)
        R, t = pose[:3, :3], pose[:3, 3]
        self._map.append((fine @ R.T + t, fine_normals @ R.T))
        self.diagnostics[int(lidar_index)] = diag
        return pose.copy()
