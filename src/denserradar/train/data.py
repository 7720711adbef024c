"""The training / inference Dataset: frames of the radar cache (:mod:`denserradar.train.cache`), normalised
(:mod:`denserradar.train.normalisation`), with dense targets from the GT store (:class:`denserradar.io.gt_store.GTStore`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from denserradar.errors import ConfigError, MissingDataError
from denserradar.geometry.grid import RadarGrid
from denserradar.io.gt_store import GTStore
from denserradar.io.types import FrameKey
from denserradar.train.cache import RadarCache
from denserradar.train.normalisation import input_reference, noise_floor_db


def doppler_phasor_channels(grid: RadarGrid, log_power_db: np.ndarray) -> np.ndarray:
    """``(2, R, E, A)`` float32 ``R̄ (sin φ, cos φ)`` of each cell's measured Doppler: φ = the phase of
    ``Σ_d P_d exp(2πi v_d / span)`` (:meth:`RadarGrid.doppler_phasor`, the circular mean's direction) and
    ``R̄ = |Σ_d P_d exp(...)| / Σ_d P_d`` ∈ [0, 1] (1: all power in one bin). ``log_power_db`` (D, R, E, A) dB."""
    # contiguous float32 exp first (the cache hands out the elevation crop as a strided view): 37 -> 17 ms a
    # mini frame, interleaved on the loaded 2-core CPU, 2026-12-24; the channels agree to 1e-6
    db = np.ascontiguousarray(log_power_db, dtype=np.float32)
    power = np.exp(db * np.float32(np.log(10.0) / 10.0)).astype(np.float64)
    phasor = grid.doppler_phasor(power)
    total = power.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(total > 0, phasor / total, 0.0)
    return np.stack([unit.imag, unit.real]).astype(np.float32)


class RadarGTDataset:
    """Map-style dataset of frames: items are the batch dict of :mod:`denserradar.models.task` (one frame,
    no batch axis). Without a GT store, ``target``/``mask`` are absent (inference). With ``radial_velocity``
    (a model with a velocity head) items also carry ``radial_velocity_phase`` ``(fR, fE, fA)`` float32, the GT
    radial velocity as the Doppler phase ``2π v / span`` of the radar grid (rad, NaN where none is known).

    With ``defer_normalisation`` an item carries ``input_db`` (D, R, E, A) float16 instead of ``input`` and
    ``log_power_max``; :func:`finish_batch` computes both on the device after the (2x smaller) transfer —
    at K-Radar size the float32 conversion on the CPU, not the read, limits the frame rate.
    """

    def __init__(self, cache: RadarCache, keys: Sequence[FrameKey | str], normalisation: dict, *,
                 gt: GTStore | None = None, output_factor: int = 2, defer_normalisation: bool = False,
                 radial_velocity: bool = False, doppler_phasor: bool = False):
        self.defer_normalisation = defer_normalisation
        self.radial_velocity = radial_velocity
        self.doppler_phasor = doppler_phasor
        self.cache = cache
        self.keys = [FrameKey.parse(k) if isinstance(k, str) else k for k in keys]
        self.normalisation = normalisation
        self.gt = gt
        self.output_factor = output_factor
        if len(normalisation["mean_db"]) != cache.grid.shape[0]:
            raise ConfigError(f"normalisation has {len(normalisation['mean_db'])} Doppler bins, "
                              f"the data {cache.grid.shape[0]}")
        if gt is not None:
            self._check_gt_grid()
            if radial_velocity and self.keys:  # one header read: fail before training, not at the first batch
                self._radial_velocity_or_raise(self.keys[0])
        self._mean = np.asarray(normalisation["mean_db"], dtype=np.float32).reshape(-1, 1, 1, 1)
        self._inv_std = (1.0 / np.asarray(normalisation["std_db"], dtype=np.float32)).reshape(-1, 1, 1, 1)
        try:
            ref = input_reference(normalisation)
        except ValueError as exc:  # a checkpoint from elsewhere: one line, not a traceback
            raise ConfigError(f"normalisation: {exc}") from exc
        self._floor_percentile = float(normalisation.get("floor_percentile", 50.0)) if ref == "noise_floor" else None

    def _check_gt_grid(self) -> None:
        f = self.gt.factor
        if f != self.output_factor:
            raise ConfigError(f"GT {self.gt.folder} is on the grid up-sampled x{f}, the model predicts "
                              f"x{self.output_factor}; build GT with --factor {self.output_factor}")
        full = RadarGrid.from_dict(self.cache.meta.get("full_grid", self.cache.meta["grid"]))
        if self.gt.fine_grid.spatial_shape != full.upsampled(f).spatial_shape:
            raise ConfigError(f"GT grid {self.gt.fine_grid.spatial_shape} is not the radar grid "
                              f"{full.spatial_shape} up-sampled x{f}")

    def _radial_velocity_or_raise(self, key: FrameKey) -> np.ndarray:
        """The GT frame's dense radial velocity (:meth:`GTStore.dense_radial_velocity`); a frame without one
        is a :class:`MissingDataError` naming the file."""
        velocity = self.gt.dense_radial_velocity(key, elevation_rows=self.cache.elevation_rows)
        if velocity is None:
            raise MissingDataError(self.gt.path(key), "GT frame has no radial_velocity_mps, which the model's "
                                   "velocity head learns from; rebuild the GT with gt.velocity: true")
        return velocity

    def __len__(self) -> int:
        return len(self.keys)

    def __getitem__(self, i: int) -> dict:
        import torch

        key = self.keys[i]
        if self.defer_normalisation:
            db = self.cache.read(key)
            item = {"input_db": torch.from_numpy(db), "key": str(key)}
            if self.doppler_phasor:
                item["doppler_phasor"] = torch.from_numpy(doppler_phasor_channels(self.cache.grid, db))
            self._add_gt(item, key)
            return item
        x = np.ascontiguousarray(self.cache.read(key), dtype=np.float32)  # (D, R, E, A) dB (the crop: a view)
        phasor = doppler_phasor_channels(self.cache.grid, x) if self.doppler_phasor else None
        log_power_max = x.max(axis=0)
        if self._floor_percentile is not None:  # "noise_floor" reference: the frame's floor per range bin
            np.subtract(x, noise_floor_db(x, self._floor_percentile)[None, :, None, None], out=x)
        # in place, no temporaries (numpy measured ~5x faster than torch for this on the busy 2-core CPU)
        np.subtract(x, self._mean, out=x)
        np.multiply(x, self._inv_std, out=x)
        item = {"input": torch.from_numpy(x), "log_power_max": torch.from_numpy(log_power_max), "key": str(key)}
        if phasor is not None:
            item["doppler_phasor"] = torch.from_numpy(phasor)
        self._add_gt(item, key)
        return item

    def _add_gt(self, item: dict, key: FrameKey) -> None:
        import torch

        if self.gt is not None:
            target, observed = self.gt.dense(key, elevation_rows=self.cache.elevation_rows)
            item["target"] = torch.from_numpy(target.astype(np.float32))
            item["mask"] = torch.from_numpy(observed)
            if self.radial_velocity:
                velocity = self._radial_velocity_or_raise(key)
                phase = self.cache.grid.doppler_phase(velocity).astype(np.float32)  # NaN stays NaN
                item["radial_velocity_phase"] = torch.from_numpy(phase)



__all__ = ["RadarGTDataset", "doppler_phasor_channels"]
