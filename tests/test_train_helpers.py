"""Tiny synthetic datasets for the training tests (K-Radar layout + contract GT), and their own checks.

A frame is exponential noise plus a few planted "objects": native cells with 30 dB more power in one
Doppler bin; the GT occupies a fixed pattern of fine sub-cells of each object cell, and every fine ray
is observed up to just behind its object (or all along when it holds none). So the mapping radar -> GT
is learnable in a few dozen steps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from denserradar.geometry.grid import RadarGrid
from denserradar.geometry.se3 import Calibration
from denserradar.gt.store import GTStore
from denserradar.io.types import FrameKey, Labels, RadarFrame

# fine sub-cells (of the 2x2x2 children of a native cell) that the GT marks occupied
SUBCELLS = np.array([[0, 0, 0], [1, 1, 1], [1, 0, 1]])


def tiny_grid(*, n_range: int = 16, n_elevation: int = 4, n_azimuth: int = 8, n_doppler: int = 4) -> RadarGrid:
    return RadarGrid.uniform(n_range=n_range, range_step_m=0.5, n_elevation=n_elevation, elevation_step_deg=4.0,
                             n_azimuth=n_azimuth, azimuth_step_deg=4.0, n_doppler=n_doppler,
                             doppler_step_mps=0.2, range_first_m=1.0)


def make_frame(grid: RadarGrid, rng: np.random.Generator, *, objects: int = 3):
    """(power (D, R, E, A) float32, object cells (K, 3) int, Doppler bins (K,))."""
    d, r, e, a = grid.shape
    power = rng.exponential(1e3, size=grid.shape).astype(np.float32)
    cells = np.stack([rng.integers(1, r - 1, objects), rng.integers(0, e, objects), rng.integers(0, a, objects)], 1)
    bins = rng.integers(0, d, objects)
    for (ri, ei, ai), b in zip(cells, bins):
        power[b, ri, ei, ai] *= 1e3
    return power, cells, bins


def gt_arrays(grid: RadarGrid, cells: np.ndarray, factor: int = 2):
    """(occupied (M, 3) int16 fine indices, visible_until (fE, fA) int16)."""
    fr, fe, fa = grid.upsampled(factor).spatial_shape
    sub = SUBCELLS if factor == 2 else np.zeros((1, 3), dtype=int)
    occ = np.unique((cells[:, None, :] * factor + sub[None]).reshape(-1, 3), axis=0)
    vis = np.full((fe, fa), fr, dtype=np.int16)
    for ri, ei, ai in occ:
        vis[ei, ai] = min(vis[ei, ai], ri + 1)
    return occ.astype(np.int16), vis


def write_dataset(root: Path, gt_dir: Path, *, grid: RadarGrid | None = None, sequences=("1", "2"),
                  frames: int = 12, seed: int = 0, factor: int = 2) -> RadarGrid:
    """A K-Radar-layout dataset under ``root`` and its GT folder (contract format) under ``gt_dir``."""
    from denserradar.io.kradar import KRadarWriter

    grid = grid or tiny_grid()
    rng = np.random.default_rng(seed)
    store = GTStore.create(gt_dir, native_grid=grid, factor=factor, config_hash="test")
    for seq in sequences:
        w = KRadarWriter(root, seq, grid=grid, calibration=Calibration(frame_diff=0))
        for i in range(1, frames + 1):
            power, cells, _ = make_frame(grid, rng)
            w.write_radar(RadarFrame(power, grid, seq, i))
            w.write_labels(Labels(seq, i, i, boxes=[]))
            occ, vis = gt_arrays(grid, cells, factor)
            store.write(FrameKey(seq, i), occ, vis, {"occupied": len(occ)})
    return grid


def tiny_config(tmp_overrides: dict | None = None):
    """Project config for tiny, fast runs (widths 8, bf16 off unless asked, no TensorBoard)."""
    from denserradar.config import deep_merge
    from denserradar.pipeline.config import load_project_config

    base = {"model": {"widths": [8, 8, 16, 16]},
            "train": {"steps": 6, "batch_size": 2, "lr": 3e-3, "warmup_steps": 2, "log_every": 2,
                      "val_every": 3, "checkpoint_every": 3, "tensorboard": False, "amp": "off",
                      "channels_last": False, "val_max_frames": 4,
                      "data": {"block_frames": 4, "gap_frames": 1}}}
    return load_project_config(None, deep_merge(base, tmp_overrides or {}))


# ---------------------------------------------------------------------------------------------- checks
def test_fixture_gt_matches_contract(tmp_path):
    grid = write_dataset(tmp_path / "data", tmp_path / "gt", sequences=("1",), frames=2)
    store = GTStore(tmp_path / "gt")
    assert store.factor == 2 and store.fine_grid == grid.upsampled(2)
    target, observed = store.dense(FrameKey("1", 1))
    assert target.shape == grid.upsampled(2).spatial_shape
    assert target.sum() > 0 and np.all(observed[target])  # occupied voxels are observed
    assert not observed.all()  # something is hidden behind the objects
