"""The Cartesian ``arr_zyx`` cube of K-Radar's devkit: axes, ROI, index ↔ x, y, z.

Geometry owns the conventions, so this is the one place where the cube's quirks are written down.

* The cube is ``(Z, Y, X)`` with 0.4 m cells; the devkit's axes are ``z = arange(-30, 30, 0.4)``,
  ``y = arange(-80, 80, 0.4)``, ``x = arange(0, 100, 0.4)`` → 150 × 400 × 250.
* The files were generated in MATLAB by evaluating, at every cell centre ``(x, y, z)``, the
  Doppler-averaged tensor at *stored* angles ``azimuth = atan(-y / x)`` and
  ``elevation = atan(z / hypot(x, y))``, trilinearly interpolated in (range, elevation, azimuth);
  cells outside the tensor's span hold −1. Since stored angles are the negated physical angles (see
  :mod:`denserradar.geometry.grid`), the file's z axis points *down*. Every devkit reader flips z on
  load (``np.flip(arr_zyx, axis=0)``) and then labels row ``i`` with ``z[i]`` again. Because the
  z axis is not symmetric (−30 … 29.6), the data of loaded row ``i`` physically lies at
  ``z[i] + 0.4`` m: :attr:`CubeGrid.z_data_m` is that physical height, :attr:`CubeGrid.z_m` the label
  the devkit uses for its points. x and y need no correction.
* The devkit's ROI (``consider_roi_cube``) picks, per axis, the cells nearest to the ROI bounds
  (``argmin |axis − bound|``), both inclusive; point coordinates are then
  ``roi_min + index · 0.4 + offset`` with offset −0.2 m (CA-CFAR, ``TYPE_OFFSET: minus``) or +0.2 m
  (OS-CFAR).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from denserradar.geometry.grid import frozen_axis

KRADAR_VOXEL_M = 0.4
# The devkit's ROI of the cube CFAR (z, y, x), metres.
KRADAR_CUBE_ROI = {"z": (-2.0, 5.6), "y": (-40.0, 39.6), "x": (0.0, 98.8)}
# Half-grid offsets of the devkit's CFAR points (metres, added to roi_min + index * voxel).
DEVKIT_CA_OFFSET_M = -0.2
DEVKIT_OS_OFFSET_M = +0.2


@dataclass(frozen=True, eq=False)
class CubeGrid:
    """Axes of a loaded (z-flipped) ``arr_zyx`` cube or of an ROI of it.

    Attributes:
        z_m: ``(Z,)`` devkit z label of each loaded row (m, ascending).
        y_m: ``(Y,)`` cell centres (m, ascending).
        x_m: ``(X,)`` cell centres (m, ascending).
        z_data_m: ``(Z,)`` physical height of the data in each loaded row (m); ``z_m + 0.4`` for
            K-Radar's cube (see the module docstring), ``z_m`` for a symmetric z axis.
    """

    z_m: np.ndarray
    y_m: np.ndarray
    x_m: np.ndarray
    z_data_m: np.ndarray

    def __post_init__(self):
        for name in ("z_m", "y_m", "x_m", "z_data_m"):
            arr = frozen_axis(getattr(self, name))
            if arr.size < 1:
                raise ValueError(f"{name} must be non-empty")
            object.__setattr__(self, name, arr)
        if self.z_data_m.shape != self.z_m.shape:
            raise ValueError(f"z_data_m {self.z_data_m.shape} must match z_m {self.z_m.shape}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_file_axes(cls, z_m, y_m, x_m) -> CubeGrid:
        """Grid of a cube *as loaded* (z flipped), given the generation axes of the file.

        Loaded row ``i`` is file row ``Z − 1 − i``, generated at file height ``z_m[Z − 1 − i]`` with the
        z axis pointing down, i.e. physically at ``−z_m[Z − 1 − i]``; the devkit labels it ``z_m[i]``.
        """
        z = np.asarray(z_m, dtype=np.float64).ravel()
        return cls(z, y_m, x_m, -z[::-1])

    @classmethod
    def kradar(cls) -> CubeGrid:
        """K-Radar's full cube: 150 × 400 × 250 (Z, Y, X), 0.4 m."""
        return cls.from_file_axes(-30.0 + KRADAR_VOXEL_M * np.arange(150), -80.0 + KRADAR_VOXEL_M * np.arange(400),
                                  KRADAR_VOXEL_M * np.arange(250))

    @classmethod
    def kradar_roi(cls) -> CubeGrid:
        """The devkit's CFAR ROI of K-Radar's cube: 20 × 200 × 248."""
        return cls.kradar().roi(**KRADAR_CUBE_ROI)

    # ------------------------------------------------------------------ sizes and ROI
    @property
    def shape(self) -> tuple[int, int, int]:
        """``(Z, Y, X)``."""
        return (self.z_m.size, self.y_m.size, self.x_m.size)

    @property
    def voxel_m(self) -> float:
        """Cell size (m), from the x axis (all axes share it on K-Radar)."""
        axis = self.x_m if self.x_m.size > 1 else (self.y_m if self.y_m.size > 1 else self.z_m)
        return float(axis[1] - axis[0]) if axis.size > 1 else KRADAR_VOXEL_M

    @property
    def min_m(self) -> tuple[float, float, float]:
        """``(z_min, y_min, x_min)``: the devkit's ``min_values`` (labels of the first cells)."""
        return (float(self.z_m[0]), float(self.y_m[0]), float(self.x_m[0]))

    def roi_slices(self, *, z=None, y=None, x=None) -> tuple[slice, slice, slice]:
        """Index slices of an ROI, the devkit's way: per axis the cells nearest to each bound, inclusive.

        Args:
            z, y, x: ``(min_m, max_m)`` or None (keep the axis whole).
        """
        out = []
        for name, axis, bounds in (("z", self.z_m, z), ("y", self.y_m, y), ("x", self.x_m, x)):
            if bounds is None:
                out.append(slice(0, axis.size))
                continue
            lo, hi = (float(b) for b in bounds)
            if not lo <= hi:
                raise ValueError(f"ROI {name} bounds must be (min, max) with min <= max, got {bounds}")
            i0, i1 = int(np.argmin(np.abs(axis - lo))), int(np.argmin(np.abs(axis - hi)))
            out.append(slice(i0, i1 + 1))
        return tuple(out)

    def roi(self, *, z=None, y=None, x=None) -> CubeGrid:
        """The sub-grid of an ROI (see :meth:`roi_slices`)."""
        sz, sy, sx = self.roi_slices(z=z, y=y, x=x)
        return CubeGrid(self.z_m[sz], self.y_m[sy], self.x_m[sx], self.z_data_m[sz])

    # ------------------------------------------------------------------ index <-> x, y, z
    def index_to_xyz(self, indices: np.ndarray, *, offset_m: float = 0.0) -> np.ndarray:
        """``(N, 3)`` (z, y, x) indices → ``(N, 3)`` x, y, z (m) as the devkit writes points:
        ``min + index · voxel + offset_m`` on each axis (labels, not the physical z; see module doc)."""
        idx = np.asarray(indices, dtype=np.float64).reshape(-1, 3)
        v = self.voxel_m
        z0, y0, x0 = self.min_m
        return np.stack([x0 + idx[:, 2] * v + offset_m, y0 + idx[:, 1] * v + offset_m,
                         z0 + idx[:, 0] * v + offset_m], axis=1)

    def index_to_physical_xyz(self, indices: np.ndarray) -> np.ndarray:
        """``(N, 3)`` integer (z, y, x) indices → ``(N, 3)`` x, y, z (m) where the cell's data really is."""
        idx = np.asarray(indices).reshape(-1, 3).astype(np.int64)
        return np.stack([self.x_m[idx[:, 2]], self.y_m[idx[:, 1]], self.z_data_m[idx[:, 0]]], axis=1)

    def cell_centers_physical(self) -> np.ndarray:
        """``(Z, Y, X, 3)`` physical x, y, z of every cell's data (m)."""
        z, y, x = np.meshgrid(self.z_data_m, self.y_m, self.x_m, indexing="ij")
        return np.stack([x, y, z], axis=-1)

    def to_dict(self) -> dict:
        return {"z_m": self.z_m.tolist(), "y_m": self.y_m.tolist(), "x_m": self.x_m.tolist(),
                "z_data_m": self.z_data_m.tolist()}

    def __eq__(self, other) -> bool:
        return isinstance(other, CubeGrid) and all(
            a.shape == b.shape and np.allclose(a, b)
            for a, b in zip((self.z_m, self.y_m, self.x_m, self.z_data_m),
                            (other.z_m, other.y_m, other.x_m, other.z_data_m)))

    def __hash__(self):
        return hash((self.shape, float(self.z_m[0]), float(self.y_m[0]), float(self.x_m[0]),
                     float(self.z_data_m[0])))

    def __repr__(self) -> str:
        return (f"CubeGrid(Z={self.z_m.size}, Y={self.y_m.size}, X={self.x_m.size}; z {self.z_m[0]:.1f}..{self.z_m[-1]:.1f}, "
                f"y {self.y_m[0]:.1f}..{self.y_m[-1]:.1f}, x {self.x_m[0]:.1f}..{self.x_m[-1]:.1f} m)")


__all__ = ["DEVKIT_CA_OFFSET_M", "DEVKIT_OS_OFFSET_M", "KRADAR_CUBE_ROI", "KRADAR_VOXEL_M", "CubeGrid"]
