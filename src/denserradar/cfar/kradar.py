"""K-Radar-faithful cube CFAR: the devkit's ``utils/util_cfar.py`` detectors and its ``arr_zyx`` cube.

What the devkit does (``docs/kradar-format.md`` of the shared material), reproduced here exactly:

* Cube: the Doppler-averaged tensor trilinearly resampled at the 0.4 m cell centres (MATLAB
  generation script; −1 outside the tensor's span), z flipped on load, cropped to the ROI
  ``z [−2, 5.6]``, ``y [−40, 39.6]``, ``x [0, 98.8]`` → 20 × 200 × 248 (:class:`~denserradar.geometry.cube.CubeGrid`).
* −1 cells (outside the tensor's span): the devkit's dataset loader clips them to 0 before anything else
  (``get_cube``: ``np.maximum(arr_cube, 0.)`` for linear power), so on data loaded the devkit's way its
  CFAR sees no −1 at all. That is the default here (``invalid="zero"``). The CFAR functions' own branch
  (−1 → 0, ``/ 1e13``, then −1 ← mean of the normalised cube) only fires on a raw, unclipped cube; it is
  the option ``invalid="mean_fill"``. Zero-filled out-of-view cells lower the CA noise estimate next to
  the field-of-view border, so the devkit's pipeline reports more detections there than mean-fill.
* Normalisation: the cube divided by 1e13 (float64).
* Window (Z, Y, X): guard [1, 2, 4], train [4, 8, 16] half-widths → N = 9,336 training cells.
* CA-CFAR: ``α · mean(training)`` with the ``"mirror"`` boundary, α = N (Pfa^(−1/N) − 1), Pfa 0.001.
* OS-CFAR: ``np.quantile(training, 1 − 0.02, method="linear")``; cells within (5, 10, 20) of a
  border are not tested.
* Detection ``cell > threshold`` (strict); points ``roi_min + index · 0.4 − 0.2`` (CA) / ``+ 0.2`` (OS),
  x, y, z, unnormalised power (+ Doppler); detected cells whose raw value is −1 are dropped.

Our points add a score column ``normalised power / threshold`` (the contract's ``score``), so a
permissive ``min_score < 1`` yields candidates for any point budget; ``min_score = 1`` gives exactly
the devkit's detections.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from denserradar.cfar.detectors import ca_cfar, cfar_score, check_cfar_settings, os_cfar
from denserradar.geometry.cube import DEVKIT_CA_OFFSET_M, DEVKIT_OS_OFFSET_M, CubeGrid
from denserradar.geometry.grid import RadarGrid
from denserradar.io.predictions import COLUMNS as PREDICTION_COLUMNS

DEVKIT_NORMALIZER = 1e13
DEVKIT_GUARD_CELLS_ZYX = (1, 2, 4)
DEVKIT_TRAIN_CELLS_ZYX = (4, 8, 16)
DEVKIT_PFA = 0.001
DEVKIT_OS_RATE = 0.02
INVALID_VALUE = -1.0
FLOAT32_MAX = float(np.finfo(np.float32).max)
POINT_COLUMNS = PREDICTION_COLUMNS  # the PRED_DIR format's columns (denserradar.io.predictions)
INVALID_HANDLING = ("zero", "mean_fill")


@dataclass(frozen=True)
class CubeCFARParams:
    """The devkit's cube CFAR settings (``DATASET.RDR_CUBE.CFAR_PARAMS``)."""

    guard_cells: tuple[int, int, int] = DEVKIT_GUARD_CELLS_ZYX
    train_cells: tuple[int, int, int] = DEVKIT_TRAIN_CELLS_ZYX
    pfa: float = DEVKIT_PFA  # CA-CFAR
    os_rate: float = DEVKIT_OS_RATE  # OS-CFAR: threshold = quantile 1 - os_rate
    offsets: str = "devkit"  # "devkit": ∓0.2 m half-grid offsets; "physical": where the data really is
    invalid: str = "zero"  # −1 cells: "zero" = the devkit's loader (clip to 0); "mean_fill" = the CFAR's own branch

    def __post_init__(self):
        if self.offsets not in ("devkit", "physical"):
            raise ValueError(f"offsets must be 'devkit' or 'physical', got {self.offsets!r}")
        if self.invalid not in INVALID_HANDLING:
            raise ValueError(f"invalid must be one of {INVALID_HANDLING}, got {self.invalid!r}")
        check_cfar_settings(self.guard_cells, self.train_cells, pfa=self.pfa, os_rate=self.os_rate)


# ---------------------------------------------------------------------------------------------- cube
def devkit_normalize(cube: np.ndarray, *, invalid: str = "zero") -> np.ndarray:
    """The devkit's normalisation of a raw cube (−1 = outside the span), float64.

    ``invalid="zero"`` (default): the dataset loader's ``max(cube, 0)`` then ``/ 1e13`` — what the devkit's
    CFAR sees in its pipeline. ``invalid="mean_fill"``: the CFAR function on an unclipped cube: −1 → 0,
    ``/ 1e13``, then the −1 cells ← the mean of that normalised cube.
    """
    if invalid not in INVALID_HANDLING:
        raise ValueError(f"invalid must be one of {INVALID_HANDLING}, got {invalid!r}")
    cube = np.asarray(cube)
    if invalid == "zero":
        return np.maximum(cube.astype(np.float64), 0.0) / DEVKIT_NORMALIZER
    bad = cube == INVALID_VALUE
    norm = np.where(bad, 0.0, cube.astype(np.float64)) / DEVKIT_NORMALIZER
    norm[bad] = norm.mean()
    return norm


class CubeResampler:
    """Trilinear resampling of an ``(R, E, A)`` polar power array onto a :class:`CubeGrid`, following the
    devkit's MATLAB generation rules: for the cell centre's polar position (stored angles), valid iff
    ``arr[i] < v <= arr[i + 1]`` exists on every axis (so exactly the first bin value is invalid);
    invalid cells get −1. Weights are precomputed once per (grid, cube) pair.

    Args:
        grid: the tensor's radar grid.
        cube: the cube cells to fill (the loaded, z-flipped orientation; see
            :mod:`denserradar.geometry.cube`).
    """

    def __init__(self, grid: RadarGrid, cube: CubeGrid):
        self.grid = grid
        self.cube = cube
        xyz = cube.cell_centers_physical().reshape(-1, 3)
        # Fractional (range, elevation, azimuth) indices through the grid's conventions.
        frac = grid.cartesian_to_index(xyz)
        shape = np.array(grid.spatial_shape)
        i0 = np.ceil(frac).astype(np.int64) - 1  # arr[i0] < v <= arr[i0 + 1]
        valid = np.all((i0 >= 0) & (i0 <= shape - 2), axis=1) & np.all(np.isfinite(frac), axis=1)
        if grid.spatial_shape[0] < 2 or grid.spatial_shape[1] < 2 or grid.spatial_shape[2] < 2:
            raise ValueError(f"trilinear resampling needs >= 2 cells per axis, grid is {grid.spatial_shape}")
        self.valid = valid.reshape(cube.shape)
        i0 = i0[valid]
        t = frac[valid] - i0  # (M, 3) in (0, 1]
        R, E, A = grid.spatial_shape
        idx = np.empty((8, i0.shape[0]), dtype=np.int64)
        w = np.empty((8, i0.shape[0]), dtype=np.float64)
        for corner in range(8):
            bits = [(corner >> 2) & 1, (corner >> 1) & 1, corner & 1]
            ir, ie, ia = (i0[:, k] + bits[k] for k in range(3))
            idx[corner] = (ir * E + ie) * A + ia
            w[corner] = np.prod([t[:, k] if bits[k] else 1.0 - t[:, k] for k in range(3)], axis=0)
        self._idx = idx.astype(np.int32 if R * E * A < 2**31 else np.int64)
        self._w = w
        self._flat_valid = np.flatnonzero(valid)

    def __call__(self, rea: np.ndarray, *, fill: float = INVALID_VALUE) -> np.ndarray:
        """``(R, E, A)`` → ``(Z, Y, X)`` float64 cube, ``fill`` outside the tensor's span."""
        rea = np.asarray(rea)
        if rea.shape != self.grid.spatial_shape:
            raise ValueError(f"array shape {rea.shape} does not match the grid {self.grid.spatial_shape}")
        flat = rea.reshape(-1).astype(np.float64, copy=False)
        vals = np.einsum("km,km->m", flat[self._idx], self._w)
        out = np.full(int(np.prod(self.cube.shape)), fill, dtype=np.float64)
        out[self._flat_valid] = vals
        return out.reshape(self.cube.shape)


@lru_cache(maxsize=4)
def _cached_resampler(grid: RadarGrid, cube: CubeGrid) -> CubeResampler:
    return CubeResampler(grid, cube)


def cube_resampler(grid: RadarGrid, cube: CubeGrid | None = None) -> CubeResampler:
    """A (cached) :class:`CubeResampler`; ``cube`` defaults to the devkit's CFAR ROI."""
    return _cached_resampler(grid, CubeGrid.kradar_roi() if cube is None else cube)


def doppler_mean_power(power: np.ndarray) -> np.ndarray:
    """``(D, R, E, A)`` → ``(R, E, A)`` float64 mean over Doppler (linear power), as the devkit."""
    power = np.asarray(power)
    if power.ndim != 4:
        raise ValueError(f"power must be (D, R, E, A), got shape {power.shape}")
    return np.add.reduce(power, axis=0, dtype=np.float64) / power.shape[0]


def build_cube(power: np.ndarray, grid: RadarGrid, cube: CubeGrid | None = None, *,
               with_doppler: bool = False):
    """The devkit's ``arr_zyx`` cube (loaded orientation) of a 4D tensor.

    Args:
        power: ``(D, R, E, A)`` linear power.
        grid: its radar grid.
        cube: the cube cells (default: the devkit's CFAR ROI, 20 × 200 × 248).
        with_doppler: also return the ``(Z, Y, X)`` Doppler cube (m/s; NaN outside the span): the
            power-weighted circular mean of the trilinearly resampled spectrum of each cube cell, i.e. the
            angle of the resampled Doppler phasors (:meth:`RadarGrid.doppler_phasor`; resampling the
            velocities themselves would average +v_max and −v_max to 0 across the wrap).

    Returns:
        ``(Z, Y, X)`` float64 power cube with −1 outside the span, or ``(cube, doppler_cube)``.
    """
    resample = cube_resampler(grid, cube)
    rea = doppler_mean_power(power)
    out = resample(rea)
    if not with_doppler:
        return out
    phasor = grid.doppler_phasor(power)
    phasor_cube = resample(phasor.real, fill=np.nan) + 1j * resample(phasor.imag, fill=np.nan)
    total_cube = np.where(resample.valid, out * power.shape[0], np.nan)
    return out, grid.phasor_velocity(phasor_cube, total_cube)


# ---------------------------------------------------------------------------------------------- CFAR
def devkit_threshold(cube_norm: np.ndarray, *, method: str, params: CubeCFARParams = CubeCFARParams(),
                     engine: str = "auto") -> np.ndarray:
    """Threshold of the devkit's CA or OS cube CFAR on a *normalised* cube (:func:`devkit_normalize`)."""
    if method == "ca":
        return ca_cfar(cube_norm, guard_cells=params.guard_cells, train_cells=params.train_cells,
                       pfa=params.pfa, mode="mirror")
    if method == "os":
        return os_cfar(cube_norm, guard_cells=params.guard_cells, train_cells=params.train_cells,
                       quantile=1.0 - params.os_rate, mode="skip", engine=engine)
    raise ValueError(f"method must be 'ca' or 'os', got {method!r}")


def cube_cfar_points(cube: np.ndarray, cube_grid: CubeGrid, *, method: str,
                     params: CubeCFARParams = CubeCFARParams(), doppler_cube: np.ndarray | None = None,
                     min_score: float = 1.0, engine: str = "auto") -> np.ndarray:
    """The devkit's cube CFAR as points.

    Args:
        cube: ``(Z, Y, X)`` ROI cube as loaded (z flipped), raw values (−1 = invalid).
        cube_grid: its axes (``CubeGrid.kradar_roi()`` for the devkit).
        method: ``"ca"`` or ``"os"``.
        params: window / Pfa / OS rate / point offsets.
        doppler_cube: optional ``(Z, Y, X)`` radial velocity (m/s); NaN column otherwise.
        min_score: keep cells with ``normalised power > min_score · threshold``; 1 = the devkit's
            detections exactly, smaller = candidates for point budgets.

    Returns:
        ``(N, 6)`` float32 ``x, y, z, power, doppler, score`` (m, linear unnormalised power, m/s,
        normalised power / threshold), in the devkit's order (C order of the cube indices).
    """
    cube = np.asarray(cube)
    if cube.shape != cube_grid.shape:
        raise ValueError(f"cube shape {cube.shape} does not match the cube grid {cube_grid.shape}")
    if doppler_cube is not None and np.shape(doppler_cube) != cube.shape:
        raise ValueError(f"doppler_cube shape {np.shape(doppler_cube)} differs from the cube {cube.shape}")
    if not np.isfinite(min_score) or min_score <= 0:
        raise ValueError(f"min_score must be > 0, got {min_score}")
    norm = devkit_normalize(cube, invalid=params.invalid)
    thr = devkit_threshold(norm, method=method, params=params, engine=engine)
    if min_score == 1.0:
        detected = norm > thr  # exactly the detector's decision
    else:  # on the stored (float32) score, so the files agree with the threshold
        detected = np.minimum(cfar_score(norm, thr), FLOAT32_MAX).astype(np.float32) > np.float32(min_score)
    detected &= cube != INVALID_VALUE  # the devkit drops detections whose raw power is -1 (mean_fill; with
    # "zero" such a cell is 0 and never above a threshold >= 0)
    idx = np.stack(np.nonzero(detected), axis=1)
    if params.offsets == "devkit":
        xyz = cube_grid.index_to_xyz(idx, offset_m=DEVKIT_CA_OFFSET_M if method == "ca" else DEVKIT_OS_OFFSET_M)
    else:
        xyz = cube_grid.index_to_physical_xyz(idx)
    pts = np.empty((idx.shape[0], 6), dtype=np.float32)
    pts[:, :3] = xyz
    pts[:, 3] = cube[detected]
    pts[:, 4] = np.nan if doppler_cube is None else np.asarray(doppler_cube)[detected]
    pts[:, 5] = np.minimum(cfar_score(norm[detected], thr[detected]), FLOAT32_MAX)
    return pts


__all__ = [
    "DEVKIT_NORMALIZER",
    "INVALID_HANDLING",
    "POINT_COLUMNS",
    "CubeCFARParams",
    "CubeResampler",
    "build_cube",
    "cube_cfar_points",
    "cube_resampler",
    "devkit_normalize",
    "devkit_threshold",
    "doppler_mean_power",
]
