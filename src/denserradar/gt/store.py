"""The GT folder on disk (``docs/contracts.md``): ``meta.json`` and one ``<seq>/<RRRRR>.npz`` per frame.

:func:`load_gt` and :func:`densify` are the helpers the training code uses.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from denserradar.errors import ConfigError, DataFormatError, MissingDataError
from denserradar.gt.voxelize import densify
from denserradar.io.atomic import save_npz, write_json

META_FILE = "meta.json"


def frame_path(gt_dir: str | Path, sequence: str, radar_index: int) -> Path:
    return Path(gt_dir) / sequence / f"{int(radar_index):05d}.npz"


def stitched_path(gt_dir: str | Path, sequence: str, radar_index: int) -> Path:
    return Path(gt_dir) / sequence / "stitched" / f"{int(radar_index):05d}.pcd"


def save_gt(path: str | Path, occupied: np.ndarray, visible_until: np.ndarray, meta: dict) -> None:
    """Write one frame's GT atomically: ``occupied`` ``(M, 3)`` int16, ``visible_until`` ``(E, A)`` int16,
    ``meta`` as a JSON string."""
    occupied = np.asarray(occupied)
    if occupied.ndim != 2 or occupied.shape[1] != 3:
        raise ValueError(f"occupied must be (M, 3), got {occupied.shape}")
    if occupied.size and (occupied.min() < 0 or occupied.max() > np.iinfo(np.int16).max):
        raise ValueError("occupied indices do not fit int16")
    save_npz(path, occupied=occupied.astype(np.int16), visible_until=np.asarray(visible_until, dtype=np.int16),
             meta=np.array(json.dumps(meta, sort_keys=True, default=float)))


def load_gt(path: str | Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """Read one GT frame.

    Returns:
        ``(occupied (M, 3) int16, visible_until (E, A) int16, meta dict)``; indices on the GT grid
        (``GT_DIR/meta.json``'s ``grid``), order (range, elevation, azimuth).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingDataError(path, "GT frame not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            occupied = z["occupied"]
            visible = z["visible_until"]
            meta = json.loads(str(z["meta"]))
    except (KeyError, ValueError, OSError, json.JSONDecodeError) as exc:
        raise DataFormatError(path, f"not a GT frame ({exc})") from exc
    if occupied.ndim != 2 or occupied.shape[1] != 3 or visible.ndim != 2:
        raise DataFormatError(path, f"bad shapes: occupied {occupied.shape}, visible_until {visible.shape}")
    return occupied, visible, meta


def read_meta(gt_dir: str | Path) -> dict | None:
    """``GT_DIR/meta.json`` as a dict, or None when absent."""
    path = Path(gt_dir) / META_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataFormatError(path, f"invalid JSON ({exc})") from exc


def prepare_gt_dir(gt_dir: str | Path, meta: dict) -> bool:
    """Create ``gt_dir`` with ``meta`` or check that the folder was made with the same config hash.

    Returns:
        True when the folder already existed with the same hash (a resumed run).

    Raises:
        ConfigError: the folder holds GT of another config (never mixed).
    """
    gt_dir = Path(gt_dir)
    old = read_meta(gt_dir)
    if old is not None:
        if old.get("config_hash") != meta["config_hash"]:
            raise ConfigError(f"{gt_dir} holds ground truth of another config (hash {old.get('config_hash')}, "
                              f"now {meta['config_hash']}); choose another output folder or delete it")
        return True
    gt_dir.mkdir(parents=True, exist_ok=True)
    write_json(gt_dir / META_FILE, meta)
    return False


__all__ = ["densify", "frame_path", "load_gt", "prepare_gt_dir", "read_meta", "save_gt", "stitched_path"]
