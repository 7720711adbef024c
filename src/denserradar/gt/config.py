"""Dense ground-truth configuration (owned by the gt package)."""

from __future__ import annotations

from denserradar.config import StrictModel


class GTConfig(StrictModel):
    window: int = 10  # t: frames stitched before and after frame k
    odometry: str = "loam-icp"  # loam-icp | kiss-icp | truth | file:PATH
    gate: str = "top30"  # radar-intensity gate
    z_offset_m: float = 0.7  # radar↔LiDAR vertical offset (not in K-Radar's calib file)
