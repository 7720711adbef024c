"""Typed frame contract: what every reader returns and every downstream step consumes.

Frames are keyed by sequence name and the 5-digit radar (tesseract) index everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from denserradar.geometry.grid import RadarGrid
from denserradar.geometry.se3 import Calibration, box_pose

# The 9 fields of K-Radar's os2-64 PCD files, in file order.
LIDAR_FIELDS = ("x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range")

# K-Radar's object classes (label files); the simulator writes the same names.
KRADAR_CLASSES = ("Sedan", "Bus or Truck", "Motorcycle", "Bicycle", "Bicycle Group", "Pedestrian",
                  "Pedestrian Group")


@dataclass(frozen=True)
class FrameKey:
    """``(sequence, radar_index)``; sorts naturally, formats as ``seq/RRRRR``."""

    sequence: str
    radar_index: int

    def __str__(self) -> str:
        return f"{self.sequence}/{self.radar_index:05d}"

    @property
    def stem(self) -> str:
        return f"{self.radar_index:05d}"

    @classmethod
    def parse(cls, text: str) -> "FrameKey":
        """The inverse of ``str()``: ``"seq/00012"`` → ``FrameKey("seq", 12)``."""
        seq, sep, idx = str(text).strip().rpartition("/")
        if not sep or not seq or not idx.isdigit():
            raise ValueError(f"frame must look like 'seq/00012', got {text!r}")
        return cls(seq, int(idx))


@dataclass
class RadarFrame:
    """One 4D radar tensor.

    Attributes:
        power: ``(D, R, E, A)`` float32 linear power (K-Radar magnitude ~1e13).
        grid: the axes of ``power`` (already cropped when only some elevation rows were read).
        sequence, radar_index: the frame's key.
        elevation_rows: the stored elevation rows of the full grid that ``power`` holds
            (``None`` = all).
    """

    power: np.ndarray
    grid: RadarGrid
    sequence: str = ""
    radar_index: int = -1
    elevation_rows: tuple[int, int] | None = None

    def __post_init__(self):
        if self.power.shape != self.grid.shape:
            raise ValueError(f"power shape {self.power.shape} does not match grid shape {self.grid.shape}")

    @property
    def key(self) -> FrameKey:
        return FrameKey(self.sequence, self.radar_index)


@dataclass
class LidarScan:
    """One LiDAR scan in the LiDAR frame.

    Attributes:
        points: ``(N, F)`` float32, columns named by ``fields`` (K-Radar: :data:`LIDAR_FIELDS`);
            x, y, z in metres are always the first three columns.
        fields: column names.
    """

    points: np.ndarray
    fields: tuple[str, ...] = LIDAR_FIELDS
    sequence: str = ""
    lidar_index: int = -1

    def __post_init__(self):
        if self.points.ndim != 2 or self.points.shape[1] != len(self.fields):
            raise ValueError(f"points shape {self.points.shape} does not match {len(self.fields)} fields")
        if tuple(self.fields[:3]) != ("x", "y", "z"):
            raise ValueError(f"first fields must be x, y, z, got {self.fields[:3]}")

    @property
    def xyz(self) -> np.ndarray:
        """``(N, 3)`` positions (m)."""
        return self.points[:, :3]

    def field(self, name: str) -> np.ndarray:
        """``(N,)`` one named column."""
        return self.points[:, self.fields.index(name)]

    def __len__(self) -> int:
        return self.points.shape[0]


@dataclass
class Box3D:
    """A labelled object in the LiDAR (os2-64) frame.

    Attributes:
        track_id: stable id of the object within its sequence (v1.0 chains resolved into ids).
        class_name: K-Radar class (e.g. ``"Sedan"``).
        center: ``(3,)`` box centre (m).
        heading_rad: yaw about +z, counter-clockwise from +x (radians; files store degrees).
        size: ``(3,)`` full length, width, height (m; files store half sizes).
        visibility: v2.1 visibility flag (``"R"``, ``"L"``, ``"L1"``) or ``None``.
        prev_index: v1.0 labels only: ``idx_prev``, the object's ``idx_obj`` in the previous
            labelled frame (−1 = new object); ``None`` for other versions. While
            :attr:`Labels.provisional_ids` is set, ``track_id`` holds the file's ``idx_obj``.
    """

    track_id: int
    class_name: str
    center: np.ndarray
    heading_rad: float
    size: np.ndarray
    visibility: str | None = None
    prev_index: int | None = None

    def __post_init__(self):
        self.center = np.asarray(self.center, dtype=np.float64).reshape(3)
        self.size = np.asarray(self.size, dtype=np.float64).reshape(3)

    @property
    def pose(self) -> np.ndarray:
        """4 × 4 box frame → LiDAR frame."""
        return box_pose(self.center, self.heading_rad)

    @property
    def heading_deg(self) -> float:
        return float(np.rad2deg(self.heading_rad))


@dataclass
class Labels:
    """The boxes of one labelled frame.

    Attributes:
        radar_index, lidar_index: indices from the label file name / header.
        boxes: objects of the frame.
        version: label format found (``"v1.0"``, ``"v1.1"``, ``"v2.0"``, ``"v2.1"``).
        timestamp: header timestamp (s) when the file has one.
        provisional_ids: ``True`` for v1.0/v1.1 files read alone: ``track_id`` is the per-frame
            ``idx_obj``; :func:`denserradar.io.labels.resolve_track_chains` (or
            ``KRadarSequence.read_labels``) turns the chains into stable ids and clears the flag.
    """

    sequence: str
    radar_index: int
    lidar_index: int
    boxes: list[Box3D] = field(default_factory=list)
    version: str = "v2.0"
    timestamp: float | None = None
    provisional_ids: bool = False

    def __len__(self) -> int:
        return len(self.boxes)

    @property
    def track_ids(self) -> np.ndarray:
        return np.array([b.track_id for b in self.boxes], dtype=np.int64)


__all__ = ["FrameKey", "RadarFrame", "LidarScan", "Box3D", "Labels", "Calibration", "LIDAR_FIELDS",
           "KRADAR_CLASSES"]
