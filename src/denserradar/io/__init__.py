"""I/O adapters: K-Radar reader/writer, PCD, labels, calibration, atomic writes, typed frames."""

from denserradar.io.types import Box3D, Calibration, FrameKey, Labels, LidarScan, RadarFrame

__all__ = ["Box3D", "Calibration", "FrameKey", "Labels", "LidarScan", "RadarFrame"]
