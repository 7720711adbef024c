"""The radar grid: the one place that owns axis order, units and sign conventions.

Conventions (K-Radar, see ``docs/kradar-format.md`` of the shared material):

* A 4D radar tensor is stored as ``(Doppler, Range, Elevation, Azimuth)`` = ``(D, R, E, A)``.
  Spatial arrays (Doppler reduced, occupancy) are ``(R, E, A)``.
* The axis files hold *stored* angle values ``arrElevation``/``arrAzimuth`` (deg). The physical
  angle of stored index ``e`` is ``elevation_deg[e] = -arrElevation[e]`` (positive up) and of stored
  index ``a`` is ``azimuth_deg[a] = -arrAzimuth[a]`` (positive to the left). So index 0 is
  +18° elevation / +53° azimuth on K-Radar.
* Cartesian radar frame: x forward, y left, z up;
  ``x = r cosθ cosφ``, ``y = r cosθ sinφ``, ``z = r sinθ`` (θ elevation, φ azimuth).
* The occupancy ground truth lives on the grid up-sampled 2× in range, elevation and azimuth
  (:meth:`RadarGrid.upsampled`): native cell ``i`` splits into fine cells ``2i`` and ``2i + 1``
  (the same cell mapping a stride-2 transposed convolution produces), so fine centres are
  ``c_i ∓ step / 4``.

All axes must be uniformly spaced; index ↔ physical conversions accept fractional indices.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

# K-Radar's axes (the devkit's info_arr.mat / arr_doppler.mat).
KRADAR_RANGE_STEP_M = 0.462890625
KRADAR_DOPPLER_STEP_MPS = 0.0603934764862060546875  # arr_doppler[1] - arr_doppler[0]
KRADAR_DOPPLER_FIRST_MPS = -1.9325912475585938

AXIS_NAMES = ("doppler", "range", "elevation", "azimuth")


def frozen_axis(values) -> np.ndarray:
    """``values`` as a read-only 1-D float64 copy: an axis of a frozen grid (``RadarGrid``, ``CubeGrid``)."""
    arr = np.asarray(values, dtype=np.float64).ravel().copy()
    arr.setflags(write=False)
    return arr


def _uniform_step(values: np.ndarray, name: str) -> float:
    if values.ndim != 1 or values.size < 1:
        raise ValueError(f"{name} axis must be a non-empty 1-D array, got shape {values.shape}")
    if values.size == 1:
        return 1.0
    diffs = np.diff(values)
    step = float(diffs.mean())
    if step == 0 or not np.allclose(diffs, step, rtol=1e-6, atol=1e-9):
        raise ValueError(f"{name} axis is not uniformly spaced (steps {diffs.min()}..{diffs.max()})")
    return step


def wrap_to_span(radial_velocity_mps, span_mps: float) -> np.ndarray:
    """Alias radial velocities (m/s, any shape) into ``[-span/2, span/2)``, the interval a radar with Doppler span
    ``span_mps`` (``2 v_max``) measures; NaN and ±inf give NaN. The one wrap of the package: the grid's
    :meth:`RadarGrid.wrap_doppler`, the odometry's residuals and the velocity errors all use it."""
    if not span_mps > 0:
        raise ValueError(f"span_mps must be > 0, got {span_mps}")
    half = span_mps / 2.0
    v = np.asarray(radial_velocity_mps, dtype=np.float64)
    finite = np.isfinite(v)
    if v.ndim == 0 or finite.all():
        return np.mod(v + half, span_mps) - half
    # np.mod on NaN takes a slow path (a mini GT frame is ~99 % unknown voxels: its phase 9.7 -> 5.6 ms, idle)
    out = np.full(v.shape, np.nan)
    out[finite] = np.mod(v[finite] + half, span_mps) - half
    return out


@dataclass(frozen=True, eq=False)
class RadarGrid:
    """Axes of a 4D radar tensor ``(D, R, E, A)``.

    Attributes:
        range_m: ``(R,)`` range bin centres, metres, increasing.
        arr_elevation_deg: ``(E,)`` *stored* elevation values (deg); physical = ``-stored``.
        arr_azimuth_deg: ``(A,)`` *stored* azimuth values (deg); physical = ``-stored``.
        doppler_mps: ``(D,)`` radial-velocity bin centres, m/s.
    """

    range_m: np.ndarray
    arr_elevation_deg: np.ndarray
    arr_azimuth_deg: np.ndarray
    doppler_mps: np.ndarray

    def __post_init__(self):
        for name in ("range_m", "arr_elevation_deg", "arr_azimuth_deg", "doppler_mps"):
            object.__setattr__(self, name, frozen_axis(getattr(self, name)))
        # Validate uniform spacing once; steps are cached.
        object.__setattr__(self, "_steps", tuple(
            _uniform_step(getattr(self, n), n)
            for n in ("doppler_mps", "range_m", "arr_elevation_deg", "arr_azimuth_deg")))

    # ------------------------------------------------------------------ construction
    @classmethod
    def uniform(cls, *, n_range: int, range_step_m: float, n_elevation: int, elevation_step_deg: float,
                n_azimuth: int, azimuth_step_deg: float, n_doppler: int, doppler_step_mps: float,
                range_first_m: float = 0.0) -> "RadarGrid":
        """A grid with angles symmetric about boresight and Doppler with zero at index ``D // 2``.

        Stored angle values ascend (as in K-Radar), so physical angles descend with the index.
        """
        el = (np.arange(n_elevation) - (n_elevation - 1) / 2.0) * elevation_step_deg
        az = (np.arange(n_azimuth) - (n_azimuth - 1) / 2.0) * azimuth_step_deg
        dop = (np.arange(n_doppler) - n_doppler // 2) * doppler_step_mps
        rng = range_first_m + np.arange(n_range) * range_step_m
        return cls(rng, el, az, dop)

    @classmethod
    def kradar(cls) -> "RadarGrid":
        """K-Radar's grid: 64 × 256 × 37 × 107 (D, R, E, A)."""
        dop = KRADAR_DOPPLER_FIRST_MPS + np.arange(64) * KRADAR_DOPPLER_STEP_MPS
        return cls(np.arange(256) * KRADAR_RANGE_STEP_M, np.arange(-18, 19), np.arange(-53, 54), dop)

    @classmethod
    def mini(cls) -> "RadarGrid":
        """A small radar for CPU demos and tests: 16 × 128 × 16 × 48 (D, R, E, A).

        Range 0–59 m at K-Radar's 0.463 m, elevation ±15° and azimuth ±47° at 2°, and the same
        ±1.93 m/s unambiguous Doppler span as K-Radar in 16 bins.
        """
        return cls.uniform(n_range=128, range_step_m=KRADAR_RANGE_STEP_M, n_elevation=16,
                           elevation_step_deg=2.0, n_azimuth=48, azimuth_step_deg=2.0, n_doppler=16,
                           doppler_step_mps=64 * KRADAR_DOPPLER_STEP_MPS / 16)

    @classmethod
    def kradar_angles(cls) -> "RadarGrid":
        """K-Radar's angular grid with range and Doppler cut for CPU training: 16 × 64 × 37 × 107 (D, R, E, A).

        Elevation ±18° and azimuth ±53° at 1° (K-Radar's ``info_arr.mat``), range 0–29.2 m at K-Radar's
        0.463 m (its first 64 of 256 bins), and K-Radar's ±1.93 m/s Doppler span in 16 bins (as ``mini``).
        """
        return cls.uniform(n_range=64, range_step_m=KRADAR_RANGE_STEP_M, n_elevation=37, elevation_step_deg=1.0,
                           n_azimuth=107, azimuth_step_deg=1.0, n_doppler=16,
                           doppler_step_mps=64 * KRADAR_DOPPLER_STEP_MPS / 16)

    @classmethod
    def preset(cls, name: str) -> "RadarGrid":
        presets = {"kradar": cls.kradar, "mini": cls.mini, "kradar-angles": cls.kradar_angles}
        if name not in presets:
            raise ValueError(f"unknown grid preset {name!r}; choose one of {sorted(presets)}")
        return presets[name]()

    def to_dict(self) -> dict:
        return {"range_m": self.range_m.tolist(), "arr_elevation_deg": self.arr_elevation_deg.tolist(),
                "arr_azimuth_deg": self.arr_azimuth_deg.tolist(), "doppler_mps": self.doppler_mps.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "RadarGrid":
        return cls(d["range_m"], d["arr_elevation_deg"], d["arr_azimuth_deg"], d["doppler_mps"])

    def digest(self) -> str:
        """Short content hash of the axes (for config hashes and cache keys)."""
        return hashlib.sha256(json.dumps(self.to_dict()).encode()).hexdigest()[:16]

    def __eq__(self, other) -> bool:
        """Same shape and axes equal within ``np.allclose`` (a grid read back from a float32 or int16
        axis file equals the one that wrote it)."""
        return isinstance(other, RadarGrid) and all(
            a.shape == b.shape and np.allclose(a, b)
            for a, b in zip(self._arrays(), other._arrays()))

    def __hash__(self):
        # Equal grids must hash equal, and equality is a tolerance: only the shape is hashed (an exact
        # digest would put grids that compare equal in different buckets). Use digest() for content keys.
        return hash(self.shape)

    def __repr__(self) -> str:
        d, r, e, a = self.shape
        return (f"RadarGrid(D={d}, R={r}, E={e}, A={a}; range {self.range_m[0]:.3f}..{self.range_m[-1]:.3f} m, "
                f"elevation {self.elevation_deg.max():+.1f}..{self.elevation_deg.min():+.1f} deg, "
                f"azimuth {self.azimuth_deg.max():+.1f}..{self.azimuth_deg.min():+.1f} deg, "
                f"doppler {self.doppler_mps[0]:+.3f}..{self.doppler_mps[-1]:+.3f} m/s)")

    def _arrays(self):
        return (self.range_m, self.arr_elevation_deg, self.arr_azimuth_deg, self.doppler_mps)

    # ------------------------------------------------------------------ sizes and steps
    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(D, R, E, A)``."""
        return (self.doppler_mps.size, self.range_m.size, self.arr_elevation_deg.size, self.arr_azimuth_deg.size)

    @property
    def spatial_shape(self) -> tuple[int, int, int]:
        """``(R, E, A)``."""
        return self.shape[1:]

    @property
    def num_cells(self) -> int:
        """Number of spatial cells ``R · E · A``."""
        r, e, a = self.spatial_shape
        return r * e * a

    @property
    def doppler_step_mps(self) -> float:
        return self._steps[0]

    @property
    def range_step_m(self) -> float:
        return self._steps[1]

    @property
    def elevation_step_deg(self) -> float:
        """Step of the *physical* elevation with the index (negative on K-Radar: −1°)."""
        return -self._steps[2]

    @property
    def azimuth_step_deg(self) -> float:
        """Step of the *physical* azimuth with the index (negative on K-Radar: −1°)."""
        return -self._steps[3]

    @property
    def elevation_deg(self) -> np.ndarray:
        """``(E,)`` physical elevation (deg, positive up) of each stored index."""
        return -self.arr_elevation_deg

    @property
    def azimuth_deg(self) -> np.ndarray:
        """``(A,)`` physical azimuth (deg, positive left) of each stored index."""
        return -self.arr_azimuth_deg

    @property
    def max_range_m(self) -> float:
        """Far edge of the last range cell."""
        return float(self.range_m[-1] + 0.5 * self.range_step_m)

    @property
    def doppler_max_mps(self) -> float:
        """Half the unambiguous span: radial speeds wrap into ``[-v_max, v_max)``."""
        return 0.5 * self.doppler_step_mps * self.doppler_mps.size

    # ------------------------------------------------------------------ index <-> physical
    def range_index(self, range_m):
        """Fractional range index of ``range_m`` (m)."""
        return (np.asarray(range_m, dtype=np.float64) - self.range_m[0]) / self.range_step_m

    def elevation_index(self, elevation_deg):
        """Fractional stored elevation index of physical ``elevation_deg``."""
        return (-np.asarray(elevation_deg, dtype=np.float64) - self.arr_elevation_deg[0]) / self._steps[2]

    def azimuth_index(self, azimuth_deg):
        """Fractional stored azimuth index of physical ``azimuth_deg``."""
        return (-np.asarray(azimuth_deg, dtype=np.float64) - self.arr_azimuth_deg[0]) / self._steps[3]

    def doppler_index(self, doppler_mps):
        """Fractional Doppler index of a radial velocity (no wrapping; see :meth:`wrap_doppler`)."""
        return (np.asarray(doppler_mps, dtype=np.float64) - self.doppler_mps[0]) / self.doppler_step_mps

    def index_to_polar(self, range_idx, elevation_idx, azimuth_idx):
        """(fractional) indices → ``(range_m, elevation_deg, azimuth_deg)`` physical values."""
        r = self.range_m[0] + np.asarray(range_idx, dtype=np.float64) * self.range_step_m
        el = -(self.arr_elevation_deg[0] + np.asarray(elevation_idx, dtype=np.float64) * self._steps[2])
        az = -(self.arr_azimuth_deg[0] + np.asarray(azimuth_idx, dtype=np.float64) * self._steps[3])
        return r, el, az

    def polar_to_index(self, range_m, elevation_deg, azimuth_deg):
        """Physical values → fractional ``(range_idx, elevation_idx, azimuth_idx)``."""
        return self.range_index(range_m), self.elevation_index(elevation_deg), self.azimuth_index(azimuth_deg)

    def index_to_cartesian(self, indices: np.ndarray) -> np.ndarray:
        """``(N, 3)`` (range, elevation, azimuth) indices → ``(N, 3)`` x, y, z (m) in the radar frame."""
        indices = np.asarray(indices, dtype=np.float64)
        r, el, az = self.index_to_polar(indices[:, 0], indices[:, 1], indices[:, 2])
        return polar_to_cartesian(r, el, az)

    def cartesian_to_index(self, xyz: np.ndarray) -> np.ndarray:
        """``(N, 3)`` radar-frame points → ``(N, 3)`` fractional (range, elevation, azimuth) indices."""
        r, el, az = cartesian_to_polar(xyz)
        return np.stack(self.polar_to_index(r, el, az), axis=1)

    def cartesian_to_cell(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest cell of each point: ``(N, 3)`` int64 indices and an ``(N,)`` bool mask of points inside
        the grid (range and field of view). Indices of outside points are clipped, not meaningful."""
        idx = np.rint(self.cartesian_to_index(xyz)).astype(np.int64)
        shape = np.array(self.spatial_shape)
        inside = np.all((idx >= 0) & (idx < shape), axis=1)
        return np.clip(idx, 0, shape - 1), inside

    def cell_centers(self) -> np.ndarray:
        """``(R, E, A, 3)`` Cartesian centre of every spatial cell (m)."""
        r, e, a = np.meshgrid(*[np.arange(n) for n in self.spatial_shape], indexing="ij")
        return self.index_to_cartesian(np.stack([r.ravel(), e.ravel(), a.ravel()], 1)).reshape(
            *self.spatial_shape, 3)

    def wrap_doppler(self, radial_velocity_mps):
        """Alias a radial velocity into the unambiguous interval ``[-v_max, v_max)``; NaN and ±inf give NaN."""
        return wrap_to_span(radial_velocity_mps, self.doppler_span_mps)

    @property
    def doppler_span_mps(self) -> float:
        """The unambiguous Doppler span ``2 v_max`` (m/s): radial speeds are known modulo this."""
        return 2.0 * self.doppler_max_mps

    def doppler_phase(self, radial_velocity_mps):
        """Phase ``2π v / span`` (rad, in ``[-π, π)``) of radial velocities (m/s, any shape, aliased or not):
        the angle a velocity takes on the periodic Doppler axis. ``v`` and ``v ± span`` have the same phase;
        NaN stays NaN."""
        v = np.asarray(radial_velocity_mps, dtype=np.float64)
        return 2 * np.pi * self.wrap_doppler(v) / self.doppler_span_mps

    def doppler_from_phase(self, phase_rad):
        """Inverse of :meth:`doppler_phase`: radial velocity (m/s) in ``[-v_max, v_max)`` of phases (rad, any
        real value, taken modulo 2π)."""
        return self.wrap_doppler(np.asarray(phase_rad, dtype=np.float64) / (2 * np.pi) * self.doppler_span_mps)

    def radial_velocity(self, spectra: np.ndarray, how: str = "circular") -> np.ndarray:
        """Radial velocity (m/s) of ``(D, N)`` linear-power Doppler spectra (one column per cell).

        ``"circular"``: the power-weighted *circular* mean over the periodic Doppler axis (the angle of
        ``Σ P_d exp(2πi v_d / span)``), which stays right when a peak straddles the ±v_max wrap;
        ``"argmax"``: the bin of peak power; ``"weighted"``: the linear power-weighted mean, biased
        towards the span's centre by the noise floor of every other bin and wrong across the wrap
        (kept for comparison; ``benchmarks/odometry.md``). Columns without power give 0.
        """
        spectra = np.asarray(spectra, dtype=np.float64)
        if spectra.ndim != 2 or spectra.shape[0] != self.doppler_mps.size:
            raise ValueError(f"spectra must be (D={self.doppler_mps.size}, N), got {spectra.shape}")
        v = self.doppler_mps
        if how == "argmax":
            return v[np.argmax(spectra, axis=0)] if spectra.shape[1] else np.zeros(0)
        total = spectra.sum(axis=0)
        if how == "weighted":
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(total > 0, (v @ spectra) / total, 0.0)
        if how != "circular":
            raise ValueError(f"how must be 'circular', 'argmax' or 'weighted', got {how!r}")
        return self.phasor_velocity(self.doppler_phasor(spectra), total)

    def doppler_phasor(self, power: np.ndarray) -> np.ndarray:
        """``Σ_d P_d exp(2πi v_d / span)`` over the Doppler axis (axis 0) of ``(D, ...)`` linear power.

        Returns the complex ``(...)`` array whose angle is the circular mean radial velocity. It is linear
        in the power, so a linear resampling (e.g. trilinear onto a Cartesian cube) of the phasors equals
        the phasor of the resampled spectra: resample this, never the velocity (which wraps)."""
        power = np.asarray(power)
        if power.ndim < 1 or power.shape[0] != self.doppler_mps.size:
            raise ValueError(f"power must be (D={self.doppler_mps.size}, ...), got {power.shape}")
        angle = 2 * np.pi * self.doppler_mps / self.doppler_span_mps
        power = power.astype(np.float64, copy=False)  # one real copy at most, never a complex one
        return np.tensordot(np.cos(angle), power, axes=(0, 0)) + 1j * np.tensordot(np.sin(angle), power, axes=(0, 0))

    def phasor_velocity(self, phasor: np.ndarray, total_power: np.ndarray) -> np.ndarray:
        """Circular mean radial velocity (m/s, in ``[-v_max, v_max)``) of :meth:`doppler_phasor` values;
        0 where ``total_power`` (the spectra's summed power, same shape) is not positive, NaN where it is NaN."""
        phasor, total_power = np.asarray(phasor), np.asarray(total_power, dtype=np.float64)
        span = self.doppler_span_mps
        v = self.wrap_doppler(np.angle(phasor) / (2 * np.pi) * span)
        return np.where(np.isnan(total_power), np.nan, np.where(total_power > 0, v, 0.0))

    # ------------------------------------------------------------------ masks and derived grids
    def fov_mask(self, xyz: np.ndarray, *, min_range_m: float | None = None,
                 max_range_m: float | None = None) -> np.ndarray:
        """``(N,)`` bool: points within the grid's range span and angular field of view (cell edges)."""
        r, el, az = cartesian_to_polar(xyz)
        ri, ei, ai = self.polar_to_index(r, el, az)
        R, E, A = self.spatial_shape
        ok = (ri >= -0.5) & (ri < R - 0.5) & (ei >= -0.5) & (ei < E - 0.5) & (ai >= -0.5) & (ai < A - 0.5)
        if min_range_m is not None:
            ok &= r >= min_range_m
        if max_range_m is not None:
            ok &= r <= max_range_m
        return ok

    def range_mask(self, min_range_m: float = 0.0, max_range_m: float = np.inf) -> np.ndarray:
        """``(R,)`` bool of range bins whose centre lies in ``[min_range_m, max_range_m]``."""
        return (self.range_m >= min_range_m) & (self.range_m <= max_range_m)

    def upsampled(self, factor: int = 2) -> "RadarGrid":
        """The fine grid: each native cell split into ``factor`` cells per spatial axis (Doppler kept).

        Native cell ``i`` ↦ fine cells ``factor·i … factor·i + factor − 1``, centred inside it.
        K-Radar: 256 × 37 × 107 → 512 × 74 × 214.
        """
        if factor < 1:
            raise ValueError(f"factor must be >= 1, got {factor}")

        def split(centres: np.ndarray, step: float) -> np.ndarray:
            offs = (np.arange(factor) - (factor - 1) / 2.0) * step / factor
            return (centres[:, None] + offs[None, :]).ravel()

        return RadarGrid(split(self.range_m, self.range_step_m),
                         split(self.arr_elevation_deg, self._steps[2]),
                         split(self.arr_azimuth_deg, self._steps[3]), self.doppler_mps)

    def crop_elevation(self, start: int, stop: int) -> "RadarGrid":
        """The grid keeping stored elevation rows ``start:stop`` (a model's elevation crop)."""
        E = self.spatial_shape[1]
        if not (0 <= start < stop <= E):
            raise ValueError(f"elevation crop {start}:{stop} outside 0:{E}")
        return RadarGrid(self.range_m, self.arr_elevation_deg[start:stop], self.arr_azimuth_deg, self.doppler_mps)

    def elevation_rows_within(self, low_deg: float, high_deg: float) -> tuple[int, int]:
        """Stored rows ``(start, stop)`` whose *physical* elevation centres lie in ``[low_deg, high_deg]``.

        The crop of ``train.data.elevation_rows`` that matches a LiDAR's vertical field of view (a model
        trained on LiDAR GT learns nothing in rows the LiDAR never sees; K-Radar's official code keeps 20 of
        37 rows for the same reason)."""
        if not low_deg < high_deg:
            raise ValueError(f"elevation bounds must satisfy low < high, got {low_deg}, {high_deg}")
        inside = np.flatnonzero((self.elevation_deg >= low_deg - 1e-9) & (self.elevation_deg <= high_deg + 1e-9))
        if inside.size == 0:
            raise ValueError(f"no elevation row of the grid lies within [{low_deg}, {high_deg}] deg")
        return int(inside[0]), int(inside[-1]) + 1

    def crop_range(self, start: int, stop: int) -> "RadarGrid":
        """The grid keeping range bins ``start:stop``."""
        R = self.spatial_shape[0]
        if not (0 <= start < stop <= R):
            raise ValueError(f"range crop {start}:{stop} outside 0:{R}")
        return RadarGrid(self.range_m[start:stop], self.arr_elevation_deg, self.arr_azimuth_deg, self.doppler_mps)

    def with_doppler(self, doppler_mps: np.ndarray) -> "RadarGrid":
        return RadarGrid(self.range_m, self.arr_elevation_deg, self.arr_azimuth_deg, doppler_mps)


def polar_to_cartesian(range_m, elevation_deg, azimuth_deg) -> np.ndarray:
    """Physical spherical → ``(..., 3)`` x fwd, y left, z up (m)."""
    r = np.asarray(range_m, dtype=np.float64)
    el = np.deg2rad(elevation_deg)
    az = np.deg2rad(azimuth_deg)
    ce = np.cos(el)
    return np.stack([r * ce * np.cos(az), r * ce * np.sin(az), r * np.sin(el)], axis=-1)


def cartesian_to_polar(xyz: np.ndarray):
    """``(..., 3)`` points → ``(range_m, elevation_deg, azimuth_deg)``, physical angles."""
    xyz = np.asarray(xyz, dtype=np.float64)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    horiz = np.hypot(x, y)
    r = np.hypot(horiz, z)
    return r, np.rad2deg(np.arctan2(z, horiz)), np.rad2deg(np.arctan2(y, x))
