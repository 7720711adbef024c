"""Training data: the preprocessed radar cache, the GT store, splits, normalisation and the Dataset.

* **Cache** (:class:`RadarCache`): per frame the elevation-cropped log power ``10·log10(power)`` (dB) as
  float16 ``(D, R, E, A)`` ``.npy`` (4× smaller than the float32 ``.mat`` and read with one ``np.load``),
  in ``CACHE_ROOT/<key>/<seq>/<RRRRR>.npy``; ``key`` hashes the source, its grid and the crop, so a
  different crop or dataset never mixes with old files. ``meta.json`` holds the cropped grid.
* **GT** (:class:`GTStore`): the contract's ``GT_DIR/<seq>/<RRRRR>.npz`` (``occupied`` fine indices,
  ``visible_until``), densified on the fly and cropped to the same elevation rows (×factor).
* **Splits** (:func:`split_frames`): ``blocks`` (default, honest: contiguous blocks per sequence with a
  gap), ``sequence`` (whole sequences), ``paper`` (random 80/20 over frames of the first 5 sequences —
  neighbouring frames leak across the split, as in the paper).
* **Normalisation** (:func:`compute_normalisation`): per-Doppler-bin mean and std of the dB values over
  train frames only; stored in the checkpoint.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from denserradar.errors import ConfigError, DataFormatError, DenserRadarError, MissingDataError
from denserradar.geometry.grid import RadarGrid
from denserradar.io.atomic import save_npy, write_json
from denserradar.io.kradar import natural_key
from denserradar.io.types import FrameKey

CACHE_VERSION = 1
POWER_FLOOR = 1e-10  # linear power floor before the log (-100 dB)


def log_power_db(power: np.ndarray) -> np.ndarray:
    """Linear power (any shape) -> ``10·log10(max(power, 1e-10))`` float32 (dB)."""
    return (10.0 * np.log10(np.maximum(np.asarray(power, dtype=np.float32), POWER_FLOOR))).astype(np.float32)


# ---------------------------------------------------------------------------------------------- cache
class RadarCache:
    """One cache folder: ``meta.json`` + ``<seq>/<RRRRR>.npy`` float16 (D, R, E, A) log power (dB).

    Attributes:
        folder: the cache folder (``CACHE_ROOT/<key>``).
        grid: the (elevation-cropped) radar grid of the cached tensors.
        elevation_rows: rows of the full grid kept (None = all).
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        meta_path = self.folder / "meta.json"
        if not meta_path.is_file():
            raise MissingDataError(meta_path, "not a radar cache (meta.json missing)")
        try:
            self.meta = json.loads(meta_path.read_text())
            self.grid = RadarGrid.from_dict(self.meta["grid"])
        except (ValueError, KeyError) as exc:
            raise DataFormatError(meta_path, f"bad cache meta ({exc})") from exc
        rows = self.meta.get("elevation_rows")
        self.elevation_rows = None if rows is None else (int(rows[0]), int(rows[1]))

    @staticmethod
    def cache_key(source: str, full_grid: RadarGrid, elevation_rows: tuple[int, int] | None) -> str:
        text = json.dumps({"v": CACHE_VERSION, "source": source, "grid": full_grid.digest(),
                           "rows": None if elevation_rows is None else list(elevation_rows)}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @classmethod
    def create(cls, root: str | Path, *, source: str, full_grid: RadarGrid,
               elevation_rows: tuple[int, int] | None = None) -> RadarCache:
        """Open (or start) the cache of ``source`` under ``root`` (a subfolder per key)."""
        key = cls.cache_key(source, full_grid, elevation_rows)
        folder = Path(root) / key
        if not (folder / "meta.json").is_file():
            grid = full_grid if elevation_rows is None else full_grid.crop_elevation(*elevation_rows)
            write_json(folder / "meta.json", {"version": CACHE_VERSION, "source": source, "key": key,
                                              "dtype": "float16", "units": "dB (10 log10 power)",
                                              "elevation_rows": elevation_rows, "grid": grid.to_dict(),
                                              "full_grid": full_grid.to_dict()})
        return cls(folder)

    def path(self, key: FrameKey) -> Path:
        return self.folder / key.sequence / f"{key.stem}.npy"

    def has(self, key: FrameKey) -> bool:
        return self.path(key).is_file()

    def write(self, key: FrameKey, log_power: np.ndarray) -> None:
        """Store ``(D, R, E, A)`` dB values (checked against the grid) as float16."""
        if log_power.shape != self.grid.shape:
            raise ValueError(f"{key}: log power {log_power.shape} does not match cache grid {self.grid.shape}")
        save_npy(self.path(key), np.asarray(log_power, dtype=np.float16))

    def read(self, key: FrameKey) -> np.ndarray:
        """``(D, R, E, A)`` float16 dB values."""
        path = self.path(key)
        if not path.is_file():
            raise MissingDataError(path, "frame not in the radar cache")
        try:
            arr = np.load(path)
        except (ValueError, OSError, EOFError) as exc:
            raise DataFormatError(path, f"unreadable cache file ({exc})") from exc
        if arr.shape != self.grid.shape:
            raise DataFormatError(path, f"shape {arr.shape}, cache grid {self.grid.shape}")
        return arr

    def keys(self) -> list[FrameKey]:
        out = []
        for seq in sorted((p for p in self.folder.iterdir() if p.is_dir()), key=lambda p: natural_key(p.name)):
            out += [FrameKey(seq.name, int(f.stem)) for f in sorted(seq.glob("[0-9]*.npy"))]
        return out


@dataclass
class CacheReport:
    written: int = 0
    skipped: int = 0  # already cached
    failed: list[tuple[str, str]] = field(default_factory=list)  # (key, problem)


def build_cache(data: str | Path, cache_root: str | Path, *, elevation_rows: tuple[int, int] | None = None,
                sequences: Sequence[str] | None = None, strict: bool = False, progress: bool = True
                ) -> tuple[RadarCache, list[FrameKey], CacheReport]:
    """Cache every labelled frame of the dataset at ``data`` (K-Radar layout, via ``io.kradar``).

    Resumable: cached frames are skipped. A bad frame is reported and skipped (raised with ``strict``).
    Returns the cache, the keys available in it for this dataset, and a report.
    """
    from denserradar.io.kradar import open_dataset

    seqs = open_dataset(data, sequences=sequences) if sequences else open_dataset(data)
    if not seqs:
        raise MissingDataError(data, "no sequences found")
    full_grid = seqs[0].grid
    source = str(Path(data).resolve())
    cache = RadarCache.create(cache_root, source=source, full_grid=full_grid, elevation_rows=elevation_rows)
    todo = [(s, FrameKey(s.name, i)) for s in seqs for i in s.labelled_radar_indices()]
    report = CacheReport()
    keys: list[FrameKey] = []
    bar = _progress(len(todo), "cache", "frame", progress)
    for seq, key in todo:
        if seq.grid != full_grid:
            raise DataFormatError(seq.root, "sequences of one dataset must share the radar grid")
        if cache.has(key):
            report.skipped += 1
            keys.append(key)
        else:
            try:
                frame = seq.read_radar(key.radar_index, elevation_rows=elevation_rows)
                cache.write(key, log_power_db(frame.power))
                report.written += 1
                keys.append(key)
            except DenserRadarError as exc:
                if strict:
                    raise
                report.failed.append((str(key), str(exc)))
        bar.update(1)
    bar.close()
    return cache, keys, report


def _progress(total: int, desc: str, unit: str, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, dynamic_ncols=True, leave=False)


# ---------------------------------------------------------------------------------------------- GT
class GTStore:
    """The GT folder of the contract: ``meta.json`` + ``<seq>/<RRRRR>.npz``.

    Attributes:
        fine_grid: the GT grid (the full radar grid up-sampled by ``factor``).
        factor: the up-sampling factor (2 for DenserRadar, 1 for the native grid).
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        meta_path = self.folder / "meta.json"
        if not meta_path.is_file():
            raise MissingDataError(meta_path, "GT folder has no meta.json")
        try:
            self.meta = json.loads(meta_path.read_text())
            self.fine_grid = RadarGrid.from_dict(self.meta["grid"])
            native = self.meta.get("native_grid")
            if "factor" in self.meta:
                self.factor = int(self.meta["factor"])
            elif native is not None:
                self.factor = int(round(len(self.meta["grid"]["range_m"]) / len(native["range_m"])))
            else:
                self.factor = 2
        except (ValueError, KeyError, TypeError) as exc:
            raise DataFormatError(meta_path, f"bad GT meta ({exc})") from exc

    def path(self, key: FrameKey) -> Path:
        return self.folder / key.sequence / f"{key.stem}.npz"

    def has(self, key: FrameKey) -> bool:
        return self.path(key).is_file()

    def load(self, key: FrameKey) -> tuple[np.ndarray, np.ndarray | None]:
        """``occupied`` (M, 3) int64 fine indices and ``visible_until`` (fE, fA) int64, checked against the grid."""
        from denserradar.gt.store import load_gt  # the GT part's reader of the contract

        path = self.path(key)
        occ, vis, _ = load_gt(path)
        occ, vis = np.asarray(occ, dtype=np.int64), np.asarray(vis, dtype=np.int64)
        shape = self.fine_grid.spatial_shape
        if occ.ndim != 2 or occ.shape[1] != 3:
            raise DataFormatError(path, f"occupied has shape {occ.shape}, expected (M, 3)")
        if occ.size and (occ.min() < 0 or np.any(occ.max(0) >= shape)):
            raise DataFormatError(path, f"occupied indices outside the GT grid {shape}")
        if vis is not None and vis.shape != shape[1:]:
            raise DataFormatError(path, f"visible_until has shape {vis.shape}, expected {shape[1:]}")
        return occ, vis

    def dense(self, key: FrameKey, *, elevation_rows: tuple[int, int] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(target, observed): bool ``(fR, fE', fA)`` on the GT grid cropped to ``elevation_rows``×factor.

        ``observed[r, e, a] = r < visible_until[e, a] or target[r, e, a]`` (all True without visibility).
        """
        occ, vis = self.load(key)
        shape = self.fine_grid.spatial_shape
        target = np.zeros(shape, dtype=bool)
        target[occ[:, 0], occ[:, 1], occ[:, 2]] = True
        if vis is None:
            observed = np.ones(shape, dtype=bool)
        else:
            observed = np.arange(shape[0])[:, None, None] < vis[None, :, :]
            observed |= target
        if elevation_rows is not None:
            f = self.factor
            sl = slice(f * elevation_rows[0], f * elevation_rows[1])
            target, observed = target[:, sl], observed[:, sl]
        return target, observed


# ---------------------------------------------------------------------------------------------- splits
def split_frames(keys: Iterable[FrameKey], *, method: str = "blocks", val_fraction: float = 0.2,
                 block_frames: int = 20, gap_frames: int = 2, paper_sequences: int = 5, seed: int = 0
                 ) -> dict:
    """Split frame keys into train and val.

    * ``blocks``: per sequence, frames (sorted by index) form contiguous blocks of ``block_frames``;
      ``round(val_fraction · blocks)`` (>= 1) seeded-random blocks of all sequences go to val and
      ``gap_frames`` train frames on each side of every val block are dropped (no near-duplicate
      neighbours across the split).
    * ``sequence``: ``round(val_fraction · sequences)`` (>= 1) seeded-random sequences go to val.
    * ``paper``: frames of the first ``paper_sequences`` sequences, a seeded random 80/20 over frames.

    Returns ``{"method", "train": [str], "val": [str], "dropped": [str], "params": {...}}`` (keys as
    ``"seq/RRRRR"``), the record stored in checkpoints and results.
    """
    keys = sorted(set(keys), key=lambda k: (natural_key(k.sequence), k.radar_index))
    if not keys:
        raise ConfigError("no frames to split")
    rng = np.random.default_rng(seed)
    by_seq: dict[str, list[FrameKey]] = {}
    for k in keys:
        by_seq.setdefault(k.sequence, []).append(k)
    seqs = list(by_seq)
    train: list[FrameKey] = []
    val: list[FrameKey] = []
    dropped: list[FrameKey] = []
    if method == "paper":
        chosen = [k for s in seqs[:paper_sequences] for k in by_seq[s]]
        perm = rng.permutation(len(chosen))
        n_train = int(round((1 - val_fraction) * len(chosen)))
        train = [chosen[i] for i in sorted(perm[:n_train])]
        val = [chosen[i] for i in sorted(perm[n_train:])]
    elif method == "sequence":
        if len(seqs) < 2:
            raise ConfigError(f"split 'sequence' needs >= 2 sequences, found {len(seqs)}; use 'blocks'")
        n_val = min(len(seqs) - 1, max(1, int(round(val_fraction * len(seqs)))))
        val_seqs = set(rng.choice(seqs, size=n_val, replace=False).tolist())
        for s in seqs:
            (val if s in val_seqs else train).extend(by_seq[s])
    elif method == "blocks":
        if block_frames < 1 or gap_frames < 0:
            raise ValueError("block_frames must be >= 1 and gap_frames >= 0")
        # blocks of all sequences are pooled, so the val share is close to val_fraction even when each
        # sequence holds only a few blocks
        blocks = [(s, by_seq[s][i:i + block_frames]) for s in seqs for i in range(0, len(by_seq[s]), block_frames)]
        if len(blocks) < 2:
            raise ConfigError(f"split 'blocks' needs >= 2 blocks of {block_frames} frames, found {len(blocks)}")
        n_val = min(len(blocks) - 1, max(1, int(round(val_fraction * len(blocks)))))
        val_blocks = set(rng.choice(len(blocks), size=n_val, replace=False).tolist())
        for s in seqs:
            frames = by_seq[s]
            flags = np.concatenate([np.full(len(b), j in val_blocks) for j, (bs, b) in enumerate(blocks) if bs == s])
            # train frames within gap_frames positions of a val frame are dropped
            near = np.zeros(len(frames), dtype=bool)
            for j in np.flatnonzero(flags):
                near[max(0, j - gap_frames):j + gap_frames + 1] = True
            for k, is_val, is_near in zip(frames, flags, near):
                (val if is_val else dropped if is_near else train).append(k)
    else:
        raise ConfigError(f"unknown split {method!r}; choose blocks, sequence or paper")
    if not train or not val:
        raise ConfigError(f"split {method!r} left {len(train)} train and {len(val)} val frames; "
                          "need more frames or a smaller block_frames")
    return {"method": method, "train": [str(k) for k in train], "val": [str(k) for k in val],
            "dropped": [str(k) for k in dropped],
            "params": {"val_fraction": val_fraction, "block_frames": block_frames, "gap_frames": gap_frames,
                       "paper_sequences": paper_sequences, "seed": seed}}


# ---------------------------------------------------------------------------------------------- normalisation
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


# ---------------------------------------------------------------------------------------------- dataset
class RadarGTDataset:
    """Map-style dataset of frames: items are the batch dict of :mod:`denserradar.train.task` (one frame,
    no batch axis). Without a GT store, ``target``/``mask`` are absent (inference).

    With ``defer_normalisation`` an item carries ``input_db`` (D, R, E, A) float16 instead of ``input`` and
    ``log_power_max``; :func:`finish_batch` computes both on the device after the (2x smaller) transfer —
    at K-Radar size the float32 conversion on the CPU, not the read, limits the frame rate.
    """

    def __init__(self, cache: RadarCache, keys: Sequence[FrameKey | str], normalisation: dict, *,
                 gt: GTStore | None = None, output_factor: int = 2, defer_normalisation: bool = False):
        self.defer_normalisation = defer_normalisation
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
        self._mean = np.asarray(normalisation["mean_db"], dtype=np.float32).reshape(-1, 1, 1, 1)
        self._inv_std = (1.0 / np.asarray(normalisation["std_db"], dtype=np.float32)).reshape(-1, 1, 1, 1)

    def _check_gt_grid(self) -> None:
        f = self.gt.factor
        if f != self.output_factor:
            raise ConfigError(f"GT {self.gt.folder} is on the grid up-sampled x{f}, the model predicts "
                              f"x{self.output_factor}; build GT with --factor {self.output_factor}")
        full = RadarGrid.from_dict(self.cache.meta.get("full_grid", self.cache.meta["grid"]))
        if self.gt.fine_grid.spatial_shape != full.upsampled(f).spatial_shape:
            raise ConfigError(f"GT grid {self.gt.fine_grid.spatial_shape} is not the radar grid "
                              f"{full.spatial_shape} up-sampled x{f}")

    def __len__(self) -> int:
        return len(self.keys)

    def __getitem__(self, i: int) -> dict:
        import torch

        key = self.keys[i]
        if self.defer_normalisation:
            item = {"input_db": torch.from_numpy(self.cache.read(key)), "key": str(key)}
            self._add_gt(item, key)
            return item
        x = self.cache.read(key).astype(np.float32)  # (D, R, E, A) dB
        log_power_max = x.max(axis=0)
        # in place, no temporaries (numpy measured ~5x faster than torch for this on the busy 2-core CPU)
        np.subtract(x, self._mean, out=x)
        np.multiply(x, self._inv_std, out=x)
        item = {"input": torch.from_numpy(x), "log_power_max": torch.from_numpy(log_power_max), "key": str(key)}
        self._add_gt(item, key)
        return item

    def _add_gt(self, item: dict, key: FrameKey) -> None:
        import torch

        if self.gt is not None:
            target, observed = self.gt.dense(key, elevation_rows=self.cache.elevation_rows)
            item["target"] = torch.from_numpy(target.astype(np.float32))
            item["mask"] = torch.from_numpy(observed)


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
