"""Ground removal on the static part of a scan (paper: RANSAC plane fit; also patchwork++).

RANSAC on a raw scan often locks onto a building wall (``shared/docs/lidar-libraries.md``: F1 0.47 with
100 hypotheses). Two guards make it reliable: candidates are pre-filtered by height (points below a
low reference height plus a band) and hypotheses whose normal is tilted more than ``max_tilt_deg``
from +z are rejected. The winning plane is refined by least squares on its inliers, and every point of
the scan within ``distance_m`` of the refined plane (or below it) is ground.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plane:
    """``normal · p + offset = 0`` with a unit ``normal`` pointing up (n_z > 0)."""

    normal: np.ndarray
    offset: float

    def signed_distance(self, xyz: np.ndarray) -> np.ndarray:
        """``(N,)`` signed distance (m), positive above the plane."""
        return np.asarray(xyz)[:, :3] @ self.normal.astype(np.float32) + np.float32(self.offset)


def fit_plane_lsq(xyz: np.ndarray) -> Plane:
    """Least-squares (total) plane through ``(N >= 3, 3)`` points: normal = smallest singular vector."""
    xyz = np.asarray(xyz, dtype=np.float64)[:, :3]
    if xyz.shape[0] < 3:
        raise ValueError(f"need at least 3 points to fit a plane, got {xyz.shape[0]}")
    centroid = xyz.mean(axis=0)
    _, _, vt = np.linalg.svd(xyz - centroid, full_matrices=False)
    n = vt[-1]
    if n[2] < 0:
        n = -n
    return Plane(n, float(-n @ centroid))


def ransac_plane(xyz: np.ndarray, *, distance_m: float = 0.2, iterations: int = 200,
                 max_tilt_deg: float = 90.0, sample_points: int = 20000, seed: int = 0) -> tuple[Plane, int]:
    """RANSAC plane (Fischler & Bolles 1981), vectorised over hypotheses.

    All ``iterations`` triples are drawn at once; each hypothesis is scored by its inlier count on a
    random subset of ``sample_points`` points; hypotheses tilted more than ``max_tilt_deg`` from +z (or
    degenerate) score −1. The best one is refined by least squares on its inliers among all points.

    Args:
        xyz: ``(N, 3)`` candidate points (m), ``N >= 3``.

    Returns:
        ``(plane, inliers)``: the refined plane and its inlier count among ``xyz``.
    """
    xyz = np.asarray(xyz)[:, :3].astype(np.float32, copy=False)
    n_pts = xyz.shape[0]
    if n_pts < 3:
        raise ValueError(f"need at least 3 points for RANSAC, got {n_pts}")
    if distance_m <= 0 or iterations < 1:
        raise ValueError(f"distance_m must be > 0 and iterations >= 1, got {distance_m}, {iterations}")
    rng = np.random.default_rng(seed)
    tri = xyz[rng.integers(0, n_pts, size=(iterations, 3))].astype(np.float64)  # (K, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    valid = norm > 1e-9
    normals[valid] /= norm[valid, None]
    normals *= np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    valid &= normals[:, 2] >= np.cos(np.deg2rad(max_tilt_deg))
    if not valid.any():
        raise ValueError(f"no RANSAC hypothesis within {max_tilt_deg} deg of horizontal")
    offsets = -np.einsum("kj,kj->k", normals, tri[:, 0])
    subset = xyz if n_pts <= sample_points else xyz[rng.choice(n_pts, sample_points, replace=False)]
    dist = subset @ normals[valid].T.astype(np.float32) + offsets[valid].astype(np.float32)  # (S, K')
    scores = np.count_nonzero(np.abs(dist) <= distance_m, axis=0)
    k = np.flatnonzero(valid)[int(np.argmax(scores))]
    plane = Plane(normals[k], float(offsets[k]))
    inliers = np.abs(plane.signed_distance(xyz)) <= distance_m
    refined = fit_plane_lsq(xyz[inliers])
    if np.rad2deg(np.arccos(np.clip(refined.normal[2], -1, 1))) <= max_tilt_deg:
        plane = refined
    return plane, int(np.count_nonzero(np.abs(plane.signed_distance(xyz)) <= distance_m))


def ransac_ground(xyz: np.ndarray, *, distance_m: float = 0.15, iterations: int = 100, max_tilt_deg: float = 12.0,
                  height_band_m: float = 0.8, reference_percentile: float = 2.0, reference_range_m: float = 40.0,
                  sample_points: int = 4000, seed: int = 0) -> tuple[np.ndarray, Plane | None]:
    """Ground mask of a scan by height-pre-filtered, tilt-constrained RANSAC.

    Candidates: points with ``z < z_ref + height_band_m``, ``z_ref`` = the ``reference_percentile``-th
    percentile of z among points within ``reference_range_m`` horizontally. Ground = points within
    ``distance_m`` of the fitted plane or below it.

    Args:
        xyz: ``(N, 3)`` points in the LiDAR frame (m; z up).

    Returns:
        ``((N,) bool ground mask, plane or None when too few points)``.
    """
    xyz = np.asarray(xyz)[:, :3].astype(np.float32, copy=False)
    if xyz.shape[0] < 3:
        return np.zeros(xyz.shape[0], dtype=bool), None
    horiz2 = xyz[:, 0] ** 2 + xyz[:, 1] ** 2
    near = xyz[horiz2 <= reference_range_m ** 2, 2]
    z_ref = float(np.percentile(near if near.size >= 3 else xyz[:, 2], reference_percentile))
    candidates = xyz[xyz[:, 2] < z_ref + height_band_m]
    if candidates.shape[0] < 3:
        return np.zeros(xyz.shape[0], dtype=bool), None
    try:
        plane, _ = ransac_plane(candidates, distance_m=distance_m, iterations=iterations,
                                max_tilt_deg=max_tilt_deg, sample_points=sample_points, seed=seed)
    except ValueError:
        return np.zeros(xyz.shape[0], dtype=bool), None
    return plane.signed_distance(xyz) <= distance_m, plane


@contextlib.contextmanager
def _quiet_stdout():
    """Silence C/C++ prints (patchwork++ writes to fd 1) for the duration of the block."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


class PatchworkGround:
    """patchwork++ ground segmentation (Lee et al. 2022), one object per sequence (it keeps state).

    ``max_range_m`` defaults to 120 m: with patchwork's 80 m default, far ground is labelled non-ground.
    """

    def __init__(self, *, sensor_height_m: float = 1.8, max_range_m: float = 120.0):
        import pypatchworkpp

        params = pypatchworkpp.Parameters()
        params.sensor_height = float(sensor_height_m)
        params.max_range = float(max_range_m)
        params.verbose = False
        with _quiet_stdout():
            self._pw = pypatchworkpp.patchworkpp(params)

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        """``(N,)`` bool ground mask of ``(N, 3)`` LiDAR-frame points."""
        xyz = np.asarray(xyz)[:, :3]
        mask = np.zeros(xyz.shape[0], dtype=bool)
        if xyz.shape[0] == 0:
            return mask
        cloud = np.concatenate([xyz, np.zeros((xyz.shape[0], 1), xyz.dtype)], axis=1).astype(np.float64)
        with _quiet_stdout():
            self._pw.estimateGround(cloud)
            idx = np.asarray(self._pw.getGroundIndices(), dtype=np.int64)
        mask[idx] = True
        return mask


class GroundRemover:
    """Factory-built ground step: ``remover(xyz) -> (N,) bool ground mask``.

    Args:
        method: ``"ransac"``, ``"patchwork"`` or ``"none"``; the other keywords are those of
            :func:`ransac_ground` / :class:`PatchworkGround`.
    """

    def __init__(self, method: str = "ransac", **kwargs):
        if method not in ("ransac", "patchwork", "none"):
            raise ValueError(f"ground method must be ransac, patchwork or none, got {method!r}")
        self.method = method
        self._ransac_kwargs = {k: v for k, v in kwargs.items() if not k.startswith("patchwork_")}
        self._patchwork = None
        if method == "patchwork":
            self._patchwork = PatchworkGround(sensor_height_m=kwargs.get("patchwork_sensor_height_m", 1.8),
                                              max_range_m=kwargs.get("patchwork_max_range_m", 120.0))

    def __call__(self, xyz: np.ndarray) -> np.ndarray:
        if self.method == "none":
            return np.zeros(np.asarray(xyz).shape[0], dtype=bool)
        if self.method == "patchwork":
            return self._patchwork(xyz)
        return ransac_ground(xyz, **self._ransac_kwargs)[0]
