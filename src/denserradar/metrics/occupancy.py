"""Cartesian occupancy IoU on a RadarOcc-style voxel grid.

RadarOcc (and the occupancy benchmarks on K-Radar) score occupancy on a Cartesian grid in the radar
frame: 0.4 m voxels, x 0–51.2 m, y −25.6–25.6 m, z −2.6–3.0 m (128 × 128 × 14 cells). A voxel is
occupied when at least one point falls in it; points outside the grid are ignored. IoU of two point
sets = |occupied by both| / |occupied by either|, ``nan`` when both are empty (undefined, the
package's one empty-set convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from denserradar.metrics.pointcloud import as_points


@dataclass(frozen=True)
class CartesianGrid:
    """An axis-aligned voxel grid in the radar frame (m). Cell ``i`` on x spans
    ``[x_min_m + i·voxel_size_m, x_min_m + (i+1)·voxel_size_m)``."""

    voxel_size_m: float = 0.4
    x_min_m: float = 0.0
    x_max_m: float = 51.2
    y_min_m: float = -25.6
    y_max_m: float = 25.6
    z_min_m: float = -2.6
    z_max_m: float = 3.0

    def __post_init__(self):
        if not (self.voxel_size_m > 0):
            raise ValueError(f"voxel_size_m must be > 0, got {self.voxel_size_m}")
        for axis in "xyz":
            lo, hi = getattr(self, f"{axis}_min_m"), getattr(self, f"{axis}_max_m")
            if not hi > lo:
                raise ValueError(f"{axis}_max_m must exceed {axis}_min_m, got {lo}..{hi}")

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(X, Y, Z)`` number of cells (the extent rounded to whole voxels)."""
        return tuple(int(round((getattr(self, f"{a}_max_m") - getattr(self, f"{a}_min_m")) / self.voxel_size_m))
                     for a in "xyz")

    def voxel_keys(self, xyz: np.ndarray) -> np.ndarray:
        """Sorted unique linear keys ``(ix·Y + iy)·Z + iz`` of the voxels holding ``(N, 3)`` points."""
        xyz = as_points(xyz)
        lo = np.array([self.x_min_m, self.y_min_m, self.z_min_m])
        idx = np.floor((xyz - lo) / self.voxel_size_m).astype(np.int64)
        shape = np.array(self.shape)
        inside = np.all((idx >= 0) & (idx < shape), axis=1)
        idx = idx[inside]
        return np.unique((idx[:, 0] * shape[1] + idx[:, 1]) * shape[2] + idx[:, 2])

    def occupancy(self, xyz: np.ndarray) -> np.ndarray:
        """``(X, Y, Z)`` bool occupancy of the points."""
        occ = np.zeros(int(np.prod(self.shape)), dtype=bool)
        occ[self.voxel_keys(xyz)] = True
        return occ.reshape(self.shape)


def occupancy_iou(pred_xyz: np.ndarray, gt_xyz: np.ndarray, *, grid: CartesianGrid | None = None) -> float:
    """IoU of the voxel occupancy of ``pred_xyz`` and ``gt_xyz`` (``(N, 3)``, ``(M, 3)`` m) on ``grid``
    (RadarOcc's by default). ``nan`` if neither set occupies a voxel of the grid."""
    grid = grid or CartesianGrid()
    kp, kg = grid.voxel_keys(pred_xyz), grid.voxel_keys(gt_xyz)
    union = np.union1d(kp, kg).size
    if union == 0:
        return float("nan")
    return float(np.intersect1d(kp, kg, assume_unique=True).size / union)
