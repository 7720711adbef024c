"""LOAM-style planar and corner features from the curvature along each scan ring (Zhang & Singh 2014).

For point ``p_i`` with ``k`` neighbours on each side along its ring (ordered by azimuth)::

    c_i = || Σ_{j=-k..k, j≠0} (p_{i+j} − p_i) || / (2k · ||p_i||)

Small ``c`` → planar feature, large ``c`` → corner (edge) feature. As in LOAM, points whose
neighbourhood spans a range jump (occlusion boundaries) or leaves the ring are not features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def ring_order(xyz: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """``(N,)`` permutation sorting points by ring, then azimuth (``atan2(y, x)``)."""
    az = np.arctan2(xyz[:, 1], xyz[:, 0])
    return np.lexsort((az, np.asarray(ring)))


def rings_from_elevation(xyz: np.ndarray, num_rings: int) -> np.ndarray:
    """Ring ids for scans without a ``ring`` field: the elevation angle quantised into ``num_rings`` bins
    spanning the scan's own elevation range."""
    el = np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]))
    lo, hi = float(el.min()), float(el.max())
    if hi <= lo:
        return np.zeros(xyz.shape[0], dtype=np.int64)
    return np.clip(((el - lo) / (hi - lo) * num_rings).astype(np.int64), 0, num_rings - 1)


def ring_curvature(xyz: np.ndarray, ring: np.ndarray, *, neighbours: int = 5,
                   max_range_jump_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """LOAM curvature of every point.

    Args:
        xyz: ``(N, 3)`` points (m), LiDAR frame.
        ring: ``(N,)`` ring (beam) id of each point.
        neighbours: ``k``, points on each side.
        max_range_jump_m: a neighbourhood with consecutive ranges differing by more is invalid.

    Returns:
        ``(curvature (N,) float64, valid (N,) bool)`` in the input order; invalid points have NaN.
    """
    xyz = np.asarray(xyz)[:, :3]
    ring = np.asarray(ring).astype(np.int64, copy=False)
    if xyz.shape[0] != ring.shape[0]:
        raise ValueError(f"xyz has {xyz.shape[0]} points but ring has {ring.shape[0]}")
    if neighbours < 1:
        raise ValueError(f"neighbours must be >= 1, got {neighbours}")
    n = xyz.shape[0]
    curv = np.full(n, np.nan)
    valid = np.zeros(n, dtype=bool)
    k = neighbours
    if n < 2 * k + 1:
        return curv, valid
    order = ring_order(xyz, ring)
    p = np.ascontiguousarray(xyz[order], dtype=np.float32)
    rg = ring[order]
    rng_m = np.sqrt(np.einsum("ij,ij->i", p, p))
    # Σ_{j≠0} (p_{i+j} − p_i) as 2k shifted local differences (float32 is ample for differences of
    # neighbours; a cumulative sum would lose precision with the scan size)
    centre = p[k:n - k]
    diff = np.zeros_like(centre)
    for j in range(1, k + 1):
        diff += p[k + j:n - k + j] - centre
        diff += p[k - j:n - k - j] - centre
    c = np.sqrt(np.einsum("ij,ij->i", diff, diff)) / (2 * k * np.maximum(rng_m[k:n - k], 1e-6))
    # same ring across the window, and no range jump between consecutive points in it
    ok = (rg[:n - 2 * k] == rg[k:n - k]) & (rg[2 * k:] == rg[k:n - k])
    jsum = np.concatenate([[0], np.cumsum(np.abs(np.diff(rng_m)) > max_range_jump_m)])  # jumps before m
    ok &= jsum[2 * k:] == jsum[:n - 2 * k]
    sorted_curv = np.full(n, np.nan)
    sorted_curv[k:n - k] = np.where(ok, c, np.nan)
    curv[order] = sorted_curv
    valid[order] = ~np.isnan(sorted_curv)
    return curv, valid


def voxel_thin(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """Row indices keeping the first point of every ``voxel_m`` cube (all rows when ``voxel_m <= 0``)."""
    if voxel_m <= 0 or xyz.shape[0] == 0:
        return np.arange(xyz.shape[0])
    keys = np.floor(np.asarray(xyz)[:, :3] / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    lin = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, first = np.unique(lin, return_index=True)
    return np.sort(first)


@dataclass
class Features:
    """LOAM features of one scan (LiDAR frame, m): ``planar`` ``(P, 3)`` and ``edges`` ``(Q, 3)`` float64."""

    planar: np.ndarray
    edges: np.ndarray

    @property
    def points(self) -> np.ndarray:
        """``(P + Q, 3)`` all features."""
        return np.concatenate([self.planar, self.edges])


def extract_features(xyz: np.ndarray, ring: np.ndarray | None, *, neighbours: int = 5,
                     planar_curvature_max: float = 0.01, edge_curvature_min: float = 0.1,
                     max_range_jump_m: float = 1.0, planar_voxel_m: float = 0.4, edge_voxel_m: float = 0.2,
                     num_rings: int = 64) -> Features:
    """Planar (``c < planar_curvature_max``) and corner (``c > edge_curvature_min``) features, each thinned
    on its voxel grid. ``ring=None`` derives rings from the elevation angle (``num_rings`` bins)."""
    if planar_curvature_max >= edge_curvature_min:
        raise ValueError(f"planar_curvature_max ({planar_curvature_max}) must be < edge_curvature_min "
                         f"({edge_curvature_min})")
    xyz = np.asarray(xyz, dtype=np.float64)[:, :3]
    if ring is None:
        ring = rings_from_elevation(xyz, num_rings)
    curv, valid = ring_curvature(xyz, ring, neighbours=neighbours, max_range_jump_m=max_range_jump_m)
    c = np.where(valid, curv, np.nan)
    with np.errstate(invalid="ignore"):
        planar = xyz[c < planar_curvature_max]
        edges = xyz[c > edge_curvature_min]
    return Features(planar[voxel_thin(planar, planar_voxel_m)], edges[voxel_thin(edges, edge_voxel_m)])
