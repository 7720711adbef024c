"""I/O adapters: K-Radar reader/writer, PCD, labels, calibration, atomic writes, typed frames.

The main entry points::

    from denserradar.io import open_dataset, KRadarWriter, read_tensor, read_pcd, read_labels
"""

from denserradar.io.calib import read_calibration, write_calibration
from denserradar.io.kradar import (
    KRadarSequence,
    KRadarWriter,
    open_dataset,
    read_description,
    read_split_file,
)
from denserradar.io.labels import read_labels, resolve_track_chains, write_labels
from denserradar.io.pcd import read_pcd, write_pcd
from denserradar.io.tensor import read_cube, read_tensor, tensor_mat_version, write_cube, write_tensor
from denserradar.io.types import Box3D, Calibration, FrameKey, Labels, LidarScan, RadarFrame

__all__ = [
    "Box3D",
    "Calibration",
    "FrameKey",
    "KRadarSequence",
    "KRadarWriter",
    "Labels",
    "LidarScan",
    "RadarFrame",
    "open_dataset",
    "read_calibration",
    "read_cube",
    "read_description",
    "read_labels",
    "read_pcd",
    "read_split_file",
    "read_tensor",
    "resolve_track_chains",
    "tensor_mat_version",
    "write_calibration",
    "write_cube",
    "write_labels",
    "write_pcd",
    "write_tensor",
]
