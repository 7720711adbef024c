"""Visibility along the rays of the GT grid: observed (free or first return) vs unobserved.

Per (elevation, azimuth) ray of the fine grid, ``visible_until[e, a]`` is the number of range cells from
0 that are observed: the cells before the first return are free, the first return's cell is observed
(occupied), everything behind it is unobserved. A ray without any return is unobserved (0) by default
(or free up to the last range cell with ``no_return="free"``).

The first returns are those of frame k's own scan (ground included: the ground blocks the ray) and of
the stitched occupied cells. Rays are taken from the radar origin, an approximation of the LiDAR's own
rays (the two sensors sit a few metres apart on K-Radar's car).
"""

from __future__ import annotations

import numpy as np


def first_return(cells: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """``(E, A)`` int64: the smallest range index of ``(K, 3)`` cells on each ray; ``R`` where none."""
    R, E, A = (int(s) for s in shape)
    out = np.full(E * A, R, dtype=np.int64)
    cells = np.asarray(cells)
    if cells.shape[0]:
        c = cells.astype(np.int64)
        np.minimum.at(out, c[:, 1] * A + c[:, 2], c[:, 0])
    return out.reshape(E, A)


def visible_until(first: np.ndarray, n_range: int, *, no_return: str = "unobserved") -> np.ndarray:
    """``(E, A)`` int16 observed range-cell counts from first-return indices (``n_range`` = no return)."""
    if no_return not in ("unobserved", "free"):
        raise ValueError(f"no_return must be 'unobserved' or 'free', got {no_return!r}")
    first = np.asarray(first, dtype=np.int64)
    hit = first < n_range
    out = np.where(hit, first + 1, 0 if no_return == "unobserved" else n_range)
    return out.astype(np.int16)


def observed_mask(visible: np.ndarray, n_range: int) -> np.ndarray:
    """``(R, E, A)`` bool: cells with ``r < visible_until[e, a]`` (the training loss's observed cells)."""
    return np.arange(n_range)[:, None, None] < np.asarray(visible)[None, :, :]
