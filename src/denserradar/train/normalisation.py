"""Input normalisation: per-Doppler-bin mean and std of the dB values over train frames only (stored in
the checkpoint), applied on the CPU (:func:`normalise`) or on the device (:func:`finish_batch`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from denserradar.io.types import FrameKey
from denserradar.train.cache import RadarCache


def compute_normalisation(cache: RadarCache, keys: Sequence[FrameKey], *, max_frames: int = 64) -> dict:
    """Per-Doppler-bin mean and std (dB) over ``keys`` (train frames only; evenly spaced subset of at most
    ``max_frames``). Returns ``{"mean_db": [D], "std_db": [D], "frames": n}``."""
    if not keys:
        raise ValueError("no frames for normalisation statistics")
    idx = np.unique(np.linspace(0, len(keys) - 1, min(len(keys), max_frames)).round().astype(int))
    d = cache.grid.shape[0]
    s1 = np.zeros(d)
    s2 = np.zeros(d)
    n = 0
    for i in idx:
        x = cache.read(keys[i]).astype(np.float64).reshape(d, -1)
        s1 += x.sum(1)
        s2 += (x * x).sum(1)
        n += x.shape[1]
    mean = s1 / n
    std = np.sqrt(np.maximum(s2 / n - mean ** 2, 0.0))
    std = np.where(std > 1e-6, std, 1.0)
    return {"mean_db": mean.tolist(), "std_db": std.tolist(), "frames": len(idx)}


def normalise(log_power: np.ndarray, normalisation: dict) -> np.ndarray:
    """(D, R, E, A) dB -> float32 ``(x - mean_d) / std_d``."""
    mean = np.asarray(normalisation["mean_db"], dtype=np.float32)[:, None, None, None]
    std = np.asarray(normalisation["std_db"], dtype=np.float32)[:, None, None, None]
    return (np.asarray(log_power, dtype=np.float32) - mean) / std


def finish_batch(batch: dict, normalisation: dict, device) -> dict:
    """Move a collated batch to ``device``; a deferred ``input_db`` (B, D, R, E, A) float16 becomes
    ``input`` (normalised float32) and ``log_power_max`` (B, R, E, A) there."""
    import torch

    out = {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
    if "input_db" in out:
        db = out.pop("input_db").float()
        mean = torch.tensor(normalisation["mean_db"], dtype=torch.float32, device=db.device).view(1, -1, 1, 1, 1)
        std = torch.tensor(normalisation["std_db"], dtype=torch.float32, device=db.device).view(1, -1, 1, 1, 1)
        out["log_power_max"] = db.amax(dim=1)
        out["input"] = db.sub_(mean).div_(std)
    return out
