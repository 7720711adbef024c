"""Static and dynamic stitching of ±t LiDAR frames into frame k (paper Sec. III-B, Eq. 1–3).

Static: each scan j's static non-ground points moved into frame k by the odometry, ``T_kj = P_k⁻¹ P_j``.
Dynamic: each object present in frame k gets its points of every window frame, stored in that frame's
box frame (:func:`denserradar.gt.split.split_scan`), moved into frame k by frame k's box pose.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from denserradar.io.types import Box3D


def transform_f32(T: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """``(N, 3)`` float32 ``T · p`` (float32 arithmetic: the scans are float32 to start with)."""
    T32 = np.asarray(T, dtype=np.float32)
    rot_t = np.ascontiguousarray(T32[:3, :3].T)
    return np.asarray(xyz, dtype=np.float32)[:, :3] @ rot_t + T32[:3, 3]


def stitch_static(clouds: Sequence[np.ndarray], transforms: Sequence[np.ndarray], *,
                  keep: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """``(ΣN_j, 3)`` float32: every cloud ``j`` ``(N_j, 3)`` moved by its 4 × 4 ``transforms[j]``.

    ``keep(moved) -> (N_j,) bool`` optionally crops each moved cloud before they are merged (cheaper
    than cropping the merged cloud)."""
    if len(clouds) != len(transforms):
        raise ValueError(f"{len(clouds)} clouds but {len(transforms)} transforms")
    parts = []
    for c, T in zip(clouds, transforms):
        if len(c):
            moved = transform_f32(T, c)
            parts.append(moved if keep is None else moved[keep(moved)])
    return np.concatenate(parts) if parts else np.zeros((0, 3), dtype=np.float32)


def stitch_dynamic(object_points: Sequence[Mapping[int, np.ndarray]], boxes_k: Sequence[Box3D], *,
                   to_frame: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Objects of frame k densified by their points in the window frames.

    Args:
        object_points: per window frame, ``track_id → (K, 3)`` points in that frame's box frame.
        boxes_k: frame k's boxes; only their tracks are stitched.
        to_frame: optional 4 × 4 applied after the box pose (e.g. LiDAR → radar).

    Returns:
        ``(points (P, 3) float32 in frame k (or ``to_frame``), track_id (P,) int64)``.
    """
    pts, ids = [], []
    for box in boxes_k:
        tid = int(box.track_id)
        clouds = [frame[tid] for frame in object_points if tid in frame and len(frame[tid])]
        if not clouds:
            continue
        T = box.pose if to_frame is None else np.asarray(to_frame) @ box.pose
        moved = transform_f32(T, np.concatenate(clouds))
        pts.append(moved)
        ids.append(np.full(moved.shape[0], tid, dtype=np.int64))
    if not pts:
        return np.zeros((0, 3), dtype=np.float32), np.zeros(0, dtype=np.int64)
    return np.concatenate(pts), np.concatenate(ids)
