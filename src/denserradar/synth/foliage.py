"""Radar through foliage: canopy (hedges, tree crowns) is partly transparent at 77 GHz.

A ray that first hits canopy returns weakly from the leaves (the vegetation material) *and* goes on:
the next solid surface behind it is cast again with the canopy removed, and its return carries the
two-way canopy loss ``2 · loss_db_per_m · L`` (``L``: the ray's chord through all canopy primitives
before that surface). The LiDAR stops at the leaves.
"""

from __future__ import annotations

import numpy as np

from denserradar.synth.scene import Primitives


def select_primitives(prims: Primitives, box_keep: np.ndarray, cyl_keep: np.ndarray) -> tuple[Primitives, np.ndarray]:
    """The primitives kept by the masks and ``(B' + C',)`` the original primitive id of each kept one
    (ids: boxes first, then ``B + cylinder``, as :class:`~denserradar.synth.raycast.Hits` numbers them)."""
    b = np.flatnonzero(box_keep)
    c = np.flatnonzero(cyl_keep)
    sub = Primitives(prims.box_center[b], prims.box_size[b], prims.box_yaw[b], prims.box_material[b],
                     prims.box_object[b], prims.cyl_base[c], prims.cyl_radius[c], prims.cyl_height[c],
                     prims.cyl_material[c], prims.cyl_object[c], prims.box_velocity[b], prims.cyl_velocity[c],
                     prims.box_yaw_rate[b], prims.cyl_yaw_rate[c])
    return sub, np.concatenate([b, prims.num_boxes + c]).astype(np.int64)


def box_chords(center, size, yaw, origin, dirs, t_max) -> np.ndarray:
    """``(N,)`` length (m) of each ray ``origin + t·dirs``, ``0 ≤ t ≤ t_max``, inside a yaw-oriented box."""
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    o = R.T @ (np.asarray(origin, float) - center)
    d = dirs @ R
    half = 0.5 * np.asarray(size, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    lo = np.where(d == 0, np.where(np.abs(o) <= half, -np.inf, np.inf), np.minimum(t1, t2)).max(1)
    hi = np.where(d == 0, np.where(np.abs(o) <= half, np.inf, -np.inf), np.maximum(t1, t2)).min(1)
    return np.clip(np.minimum(hi, t_max) - np.maximum(lo, 0.0), 0.0, None)


def cylinder_chords(base, radius, height, origin, dirs, t_max) -> np.ndarray:
    """``(N,)`` length (m) of each ray, ``0 ≤ t ≤ t_max``, inside a vertical finite cylinder."""
    o = np.asarray(origin, float) - base
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    a = dx * dx + dy * dy
    b = 2 * (o[0] * dx + o[1] * dy)
    cc = o[0] ** 2 + o[1] ** 2 - radius ** 2
    disc = b * b - 4 * a * cc
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.maximum(disc, 0.0))
        lo = np.where(a > 1e-12, (-b - sq) / (2 * a), np.where(cc <= 0, -np.inf, np.inf))
        hi = np.where(a > 1e-12, (-b + sq) / (2 * a), np.where(cc <= 0, np.inf, -np.inf))
        lo = np.where(disc < 0, np.inf, lo)
        hi = np.where(disc < 0, -np.inf, hi)
        z1 = (0.0 - o[2]) / dz
        z2 = (height - o[2]) / dz
    zlo = np.where(dz == 0, np.where((o[2] >= 0) & (o[2] <= height), -np.inf, np.inf), np.minimum(z1, z2))
    zhi = np.where(dz == 0, np.where((o[2] >= 0) & (o[2] <= height), np.inf, -np.inf), np.maximum(z1, z2))
    lo, hi = np.maximum(lo, zlo), np.minimum(hi, zhi)
    return np.clip(np.minimum(hi, t_max) - np.maximum(lo, 0.0), 0.0, None)


def canopy_path_length(origin: np.ndarray, dirs: np.ndarray, t_max: np.ndarray, prims: Primitives,
                       box_mask: np.ndarray, cyl_mask: np.ndarray) -> np.ndarray:
    """``(N,)`` summed chord (m) of each ray through the masked canopy primitives before ``t_max`` (N,)."""
    total = np.zeros(len(dirs))
    for b in np.flatnonzero(box_mask):
        total += box_chords(prims.box_center[b], prims.box_size[b], float(prims.box_yaw[b]), origin, dirs, t_max)
    for k in np.flatnonzero(cyl_mask):
        total += cylinder_chords(prims.cyl_base[k], float(prims.cyl_radius[k]), float(prims.cyl_height[k]), origin,
                                 dirs, t_max)
    return total
