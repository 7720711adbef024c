"""CFAR detectors as pure N-d array functions (no I/O).

Every detector returns the *threshold* array (same shape as ``power``); detection is
``power > threshold`` (strict, as K-Radar's devkit), and :func:`cfar_score` gives ``power / threshold``
(thresholding the score at ``s`` ≡ scaling the threshold by ``s``).

The training window follows the devkit: per-axis half-widths ``guard_cells`` ``g`` and
``train_cells`` ``t``; the window is the ``2(g + t) + 1`` box around the cell under test minus the
``2g + 1`` guard box (which contains the cell itself), so ``N = Π(2(g+t)+1) − Π(2g+1)`` training cells.

Boundary modes use scipy.ndimage's vocabulary (``d c b a | a b c d | d c b a`` = ``"reflect"``,
``d c b | a b c d | c b a`` = ``"mirror"``, ``"nearest"``, ``"wrap"``, ``"constant"`` with ``cval``)
plus ``"skip"``: a cell whose window leaves the array is not tested (threshold ``+inf``), as the
devkit's OS-CFAR loop does.

Algorithms:

* CA / GO / SO: separable running box sums (:func:`scipy.ndimage.uniform_filter1d`, O(N) whatever the
  window size): training sum = box(g + t) − box(g).
* OS, exact (same value as ``np.quantile(training_cells, q, method="linear")``): values are replaced
  by their global ranks and a two-level rank histogram slides along the last axis (Huang's
  algorithm in 3-D): moving one cell updates only the cells whose training status changes (two
  faces of the outer box, two faces of the guard box), and the k-th largest rank is found by scanning
  coarse then fine bins. Runs in numba when it is installed (``engine="numba"``); otherwise (or for
  an explicit ``footprint``) an exact numpy engine gathers the windows in blocks and partitions them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np

from denserradar.optional import numba_available

BOUNDARY_MODES = ("reflect", "mirror", "nearest", "wrap", "constant", "skip")
# scipy.ndimage mode → np.pad mode (same extension rule).
_NP_PAD_MODE = {"reflect": "symmetric", "mirror": "reflect", "nearest": "edge", "wrap": "wrap",
                "constant": "constant"}
OS_ENGINES = ("auto", "numba", "numpy")
_NUMBA_MAX_TRAIN = 32767  # int16 histogram counts


# ---------------------------------------------------------------------------------------------- checks
def _as_power(power, name: str = "power") -> np.ndarray:
    arr = np.asarray(power)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    if arr.ndim < 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty array with at least 1 dimension, got shape {arr.shape}")
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):  # one cheap pass when all is well
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _cells(cells, ndim: int, name: str) -> tuple[int, ...]:
    if np.isscalar(cells):
        cells = (cells,) * ndim
    cells = tuple(cells)
    if len(cells) != ndim:
        raise ValueError(f"{name} must have one entry per axis ({ndim}), got {cells}")
    out = []
    for c in cells:
        if isinstance(c, (bool, np.bool_)) or not float(c).is_integer() or c < 0:
            raise ValueError(f"{name} must be non-negative integers, got {cells}")
        out.append(int(c))
    return tuple(out)


def _check_mode(mode: str) -> None:
    if mode not in BOUNDARY_MODES:
        raise ValueError(f"unknown boundary mode {mode!r}; choose one of {list(BOUNDARY_MODES)}")


def window_mask(guard_cells: Sequence[int], train_cells: Sequence[int]) -> np.ndarray:
    """Boolean training footprint of shape ``2(g + t) + 1`` per axis (guard box and centre False)."""
    guard = _cells(guard_cells, len(guard_cells), "guard_cells")
    train = _cells(train_cells, len(guard), "train_cells")
    outer = tuple(2 * (g + t) + 1 for g, t in zip(guard, train))
    mask = np.ones(outer, dtype=bool)
    mask[tuple(slice(t, t + 2 * g + 1) for g, t in zip(guard, train))] = False
    return mask


def num_training_cells(guard_cells: Sequence[int], train_cells: Sequence[int]) -> int:
    """``N = Π(2(g + t) + 1) − Π(2g + 1)``."""
    guard = _cells(guard_cells, len(guard_cells), "guard_cells")
    train = _cells(train_cells, len(guard), "train_cells")
    return int(np.prod([2 * (g + t) + 1 for g, t in zip(guard, train)]) - np.prod([2 * g + 1 for g in guard]))


def _window(power: np.ndarray, guard_cells, train_cells):
    if guard_cells is None or train_cells is None:
        raise ValueError("give guard_cells and train_cells (or a footprint)")
    guard = _cells(guard_cells, power.ndim, "guard_cells")
    train = _cells(train_cells, power.ndim, "train_cells")
    n = num_training_cells(guard, train)
    if n < 1:
        raise ValueError(f"the window has no training cells (guard_cells={guard}, train_cells={train})")
    return guard, train, n


# ---------------------------------------------------------------------------------------------- alpha/Pfa
def ca_alpha(pfa: float, n_train: int) -> float:
    """CA-CFAR multiplier for exponential (square-law) noise: ``α = N (Pfa^(−1/N) − 1)``."""
    _check_pfa(pfa)
    if n_train < 1:
        raise ValueError(f"n_train must be >= 1, got {n_train}")
    return float(n_train * (pfa ** (-1.0 / n_train) - 1.0))


def ca_pfa(alpha: float, n_train: int) -> float:
    """Inverse of :func:`ca_alpha`: ``Pfa = (1 + α / N)^(−N)``."""
    if alpha <= 0:
        raise ValueError(f"alpha must be > 0, got {alpha}")
    return float((1.0 + alpha / n_train) ** (-n_train))


def os_pfa(n_train: int, rank: int, scale: float = 1.0) -> float:
    """Pfa of OS-CFAR on exponential noise with threshold ``scale · X_(rank)`` (rank-th smallest,
    1-based): ``Pfa = Π_{i=0}^{rank−1} (N − i) / (N − i + scale)``."""
    if not 1 <= rank <= n_train:
        raise ValueError(f"rank must be in [1, {n_train}], got {rank}")
    if scale <= 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    i = np.arange(rank, dtype=np.float64)
    return float(np.exp(np.sum(np.log(n_train - i) - np.log(n_train - i + scale))))


def so_go_pfa(kind: str, t: float, n_half: int) -> float:
    """Pfa of SO/GO-CFAR on exponential noise, threshold ``t · S`` with ``S`` the smaller/greater of
    the two half-window *sums* of ``n_half`` cells each (Gandhi & Kassam):
    ``P_SO = 2 Σ_{k<n} C(n−1+k, k) (2 + t)^−(n+k)``, ``P_GO = 2 (1 + t)^−n − P_SO``."""
    if kind not in ("so", "go"):
        raise ValueError(f"kind must be 'so' or 'go', got {kind!r}")
    k = np.arange(n_half, dtype=np.float64)
    log_binom = np.array([math.lgamma(n_half + kk) - math.lgamma(kk + 1) - math.lgamma(n_half) for kk in k])
    p_so = 2.0 * float(np.sum(np.exp(log_binom - (n_half + k) * np.log(2.0 + t))))
    return p_so if kind == "so" else 2.0 * (1.0 + t) ** (-n_half) - p_so


def _check_pfa(pfa: float, name: str = "pfa") -> None:
    if not (isinstance(pfa, (int, float, np.floating)) and 0.0 < float(pfa) < 1.0):
        raise ValueError(f"{name} must be in (0, 1), got {pfa!r}")


def check_cfar_settings(guard_cells, train_cells, *, pfa: float | None = None, os_rate: float | None = None,
                        ndim: int = 3) -> None:
    """The one check of a CFAR setting (parameter objects and the config call it): windows of ``ndim``
    non-negative integer half-widths with at least one training cell, ``pfa`` and ``os_rate`` in (0, 1).

    Raises:
        ValueError: naming the bad value.
    """
    guard, train = _cells(guard_cells, ndim, "guard_cells"), _cells(train_cells, ndim, "train_cells")
    if num_training_cells(guard, train) < 1:
        raise ValueError(f"the window has no training cells (guard_cells={guard}, train_cells={train})")
    if pfa is not None:
        _check_pfa(pfa)
    if os_rate is not None:
        _check_pfa(os_rate, "os_rate")


# ---------------------------------------------------------------------------------------------- box sums
def _box_mean(x: np.ndarray, half_widths: Sequence[int], mode: str, cval: float):
    """``(mean, size, shift)``: the running mean of ``x − shift`` over the box (a new array) and the box
    size, so that ``box_sum = size · (mean + shift)``."""
    if mode == "skip":
        mode = "nearest"
    shift = 0.0
    if mode == "constant" and cval != 0.0:
        # Sequential 1-D passes would pad later axes with cval instead of box sums of cval:
        # sum over the extended box of x = sum of (x − cval) with zeros outside + cval · box size.
        x, shift = x - cval, float(cval)
    out = x
    size = 1
    for axis, h in enumerate(half_widths):
        if h == 0:
            continue
        w = 2 * h + 1
        out = _running_mean(out, w, axis, mode)
        size *= w
    if out is x:
        out = x.copy()
    return out, size, shift


def box_sum(x: np.ndarray, half_widths: Sequence[int], *, mode: str = "mirror", cval: float = 0.0) -> np.ndarray:
    """Sum of ``x`` over the centred box of half-widths ``half_widths`` at every cell (O(N) per axis).

    ``mode`` is a scipy.ndimage boundary mode (``"skip"`` is treated as ``"nearest"``).
    """
    mean, size, shift = _box_mean(x, half_widths, mode, cval)
    mean *= size
    if shift:
        mean += shift * size
    return mean


_POOL = None
_THREADED_MIN_CELLS = 200_000
_MAX_THREADS: int | None = None  # None: up to the CPU count (box sums use at most 2)


def set_cfar_threads(n: int | None) -> None:
    """Cap the threads the detectors use (``1`` inside worker processes; ``None`` = CPU count)."""
    global _MAX_THREADS, _POOL
    if n is not None and n < 1:
        raise ValueError(f"threads must be >= 1 or None, got {n}")
    _MAX_THREADS = n
    _POOL = None


def _threads(limit: int) -> int:
    n = min(limit, os.cpu_count() or 1)
    return n if _MAX_THREADS is None else max(1, min(n, _MAX_THREADS))


def _running_mean(x: np.ndarray, size: int, axis: int, mode: str) -> np.ndarray:
    """``uniform_filter1d`` along ``axis``; large arrays are split along another axis over two threads
    (scipy releases the GIL; the result is bit-identical)."""
    global _POOL
    from scipy.ndimage import uniform_filter1d

    out = np.empty_like(x)
    threads = _threads(2)
    if x.size < _THREADED_MIN_CELLS or x.ndim < 2 or threads < 2:
        return uniform_filter1d(x, size, axis=axis, mode=mode, cval=0.0, output=out)
    split = max((d for d in range(x.ndim) if d != axis), key=lambda d: x.shape[d])
    n = x.shape[split]
    parts = [tuple(slice(i * n // threads, (i + 1) * n // threads) if d == split else slice(None)
                   for d in range(x.ndim)) for i in range(threads)]
    if _POOL is None or _POOL[0] != os.getpid():  # (re)create after a fork: threads do not survive it
        from concurrent.futures import ThreadPoolExecutor

        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=threads, thread_name_prefix="cfar-box"))
    list(_POOL[1].map(lambda sl: uniform_filter1d(x[sl], size, axis=axis, mode=mode, cval=0.0, output=out[sl]),
                   parts))
    return out


def training_sum(x: np.ndarray, guard_cells, train_cells, *, mode: str = "mirror", cval: float = 0.0) -> np.ndarray:
    """Sum over the training cells (outer box minus guard box) at every cell."""
    return weighted_training_sum(x, guard_cells, train_cells, weight=1.0, mode=mode, cval=cval)


def weighted_training_sum(x: np.ndarray, guard_cells, train_cells, *, weight: float, mode: str = "mirror",
                          cval: float = 0.0) -> np.ndarray:
    """``weight ·`` :func:`training_sum`, combined in place (fewer passes over the array)."""
    outer = tuple(g + t for g, t in zip(guard_cells, train_cells))
    mo, so, shift = _box_mean(x, outer, mode, cval)
    mg, sg, _ = _box_mean(x, guard_cells, mode, cval)
    np.multiply(mo, so * weight, out=mo)
    np.multiply(mg, sg * weight, out=mg)
    np.subtract(mo, mg, out=mo)
    if shift:
        mo += shift * (so - sg) * weight
    return mo


def _interior(shape, margins) -> tuple[slice, ...]:
    return tuple(slice(m, n - m) for n, m in zip(shape, margins))


def _skip_borders(threshold: np.ndarray, margins) -> np.ndarray:
    inside = np.zeros(threshold.shape, dtype=bool)
    inside[_interior(threshold.shape, margins)] = True
    threshold[~inside] = np.inf
    return threshold


# ---------------------------------------------------------------------------------------------- CA / GO / SO
def ca_cfar(power, *, guard_cells=None, train_cells=None, pfa: float | None = None, alpha: float | None = None,
            footprint: np.ndarray | None = None, mode: str = "mirror", cval: float = 0.0) -> np.ndarray:
    """Cell-averaging CFAR threshold ``α · mean(training cells)``.

    Args:
        power: N-d linear power (any real dtype; computed in float64).
        guard_cells, train_cells: per-axis half-widths (ints, or one int for every axis).
        pfa: design false-alarm rate; ``α = N (Pfa^(−1/N) − 1)``. Give ``pfa`` or ``alpha``.
        alpha: the multiplier directly.
        footprint: optional explicit boolean training footprint (odd shape, centred); replaces the
            guard/train box (then guard_cells/train_cells may be None). Computed by direct correlation.
        mode: boundary mode (see module docstring); ``cval`` for ``"constant"``.

    Returns:
        float64 threshold, same shape as ``power`` (``+inf`` where ``mode="skip"`` leaves cells untested).
    """
    x = _as_power(power)
    _check_mode(mode)
    if (pfa is None) == (alpha is None):
        raise ValueError("give exactly one of pfa or alpha")
    if footprint is not None:
        fp = _check_footprint(footprint, x.ndim)
        n = int(fp.sum())
        a = ca_alpha(pfa, n) if alpha is None else _positive(alpha, "alpha")
        from scipy.ndimage import correlate

        m = "nearest" if mode == "skip" else mode
        thr = a * correlate(x, fp.astype(np.float64), mode=m, cval=cval) / n
        if mode == "skip":
            _skip_borders(thr, [s // 2 for s in fp.shape])
        return thr
    guard, train, n = _window(x, guard_cells, train_cells)
    a = ca_alpha(pfa, n) if alpha is None else _positive(alpha, "alpha")
    thr = weighted_training_sum(x, guard, train, weight=a / n, mode=mode, cval=cval)
    if mode == "skip":
        _skip_borders(thr, [g + t for g, t in zip(guard, train)])
    return thr


def _positive(v, name):
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return float(v)


def _shifted_box_sum(x: np.ndarray, lo: Sequence[int], hi: Sequence[int], mode: str, cval: float) -> np.ndarray:
    """Sum of ``x[i + lo : i + hi + 1]`` (per-axis offsets, inclusive) at every cell, by padding + cumsum."""
    m = "nearest" if mode == "skip" else mode
    out = x
    for axis, (a, b) in enumerate(zip(lo, hi)):
        if a > b:
            return np.zeros_like(x)
        pad_lo, pad_hi = max(0, -a), max(0, b)
        widths = [(0, 0)] * x.ndim
        widths[axis] = (pad_lo, pad_hi)
        kw = {"constant_values": cval} if m == "constant" else {}
        padded = np.pad(out, widths, mode=_NP_PAD_MODE[m], **kw) if (pad_lo or pad_hi) else out
        c = np.cumsum(padded, axis=axis)
        zero = np.zeros_like(np.take(c, [0], axis=axis))
        c = np.concatenate([zero, c], axis=axis)
        n = x.shape[axis]
        start = np.arange(n) + a + pad_lo
        out = np.take(c, start + (b - a + 1), axis=axis) - np.take(c, start, axis=axis)
        cval = cval * (b - a + 1)  # later axes pad with box sums of the constant
    return out


def go_so_cfar(power, *, kind: str, axis: int = 0, guard_cells, train_cells, pfa: float | None = None,
               alpha: float | None = None, mode: str = "mirror", cval: float = 0.0) -> np.ndarray:
    """Greatest-of (``kind="go"``) / smallest-of (``"so"``) CFAR: the training cells split into the
    leading half (offset along ``axis`` < 0) and the lagging half (> 0); threshold
    ``α · max/min(mean_lead, mean_lag)``. Training cells at offset 0 along ``axis`` belong to neither.

    With ``pfa``, ``α`` is solved from :func:`so_go_pfa` (exact for exponential noise in 1-D windows;
    for N-d windows the halves are treated as independent sets of ``N_half`` cells, same formula).
    """
    if kind not in ("go", "so"):
        raise ValueError(f"kind must be 'go' or 'so', got {kind!r}")
    x = _as_power(power)
    _check_mode(mode)
    if not -x.ndim <= axis < x.ndim:
        raise ValueError(f"axis {axis} out of range for a {x.ndim}-d array")
    axis %= x.ndim
    guard, train, _ = _window(x, guard_cells, train_cells)
    if train[axis] < 1:
        raise ValueError(f"train_cells along axis {axis} must be >= 1 for GO/SO-CFAR")
    if (pfa is None) == (alpha is None):
        raise ValueError("give exactly one of pfa or alpha")
    outer = [g + t for g, t in zip(guard, train)]
    halves = []
    for sign in (-1, 1):
        lo_o = [-o for o in outer]
        hi_o = list(outer)
        lo_g = [-g for g in guard]
        hi_g = list(guard)
        if sign < 0:
            hi_o[axis], hi_g[axis] = -1, -1
        else:
            lo_o[axis], lo_g[axis] = 1, 1
        s = _shifted_box_sum(x, lo_o, hi_o, mode, cval) - _shifted_box_sum(x, lo_g, hi_g, mode, cval)
        halves.append(s)
    mask = window_mask(guard, train)
    n_half = int(mask.take(np.arange(outer[axis]), axis=axis).sum())
    if alpha is None:
        _check_pfa(pfa)
        from scipy.optimize import brentq

        t = brentq(lambda tt: so_go_pfa(kind, tt, n_half) - pfa, 1e-12, 1e6, xtol=1e-14, rtol=1e-13)
        alpha = t * n_half
    alpha = _positive(alpha, "alpha")
    pick = np.maximum if kind == "go" else np.minimum
    thr = alpha * pick(halves[0], halves[1]) / n_half
    if mode == "skip":
        _skip_borders(thr, outer)
    return thr


def go_cfar(power, **kw) -> np.ndarray:
    """Greatest-of CFAR (see :func:`go_so_cfar`)."""
    return go_so_cfar(power, kind="go", **kw)


def so_cfar(power, **kw) -> np.ndarray:
    """Smallest-of CFAR (see :func:`go_so_cfar`)."""
    return go_so_cfar(power, kind="so", **kw)


# ---------------------------------------------------------------------------------------------- OS
def quantile_positions(n: int, quantile: float) -> tuple[int, int, float]:
    """``(lo, hi, gamma)`` of ``np.quantile(..., method="linear")`` over ``n`` sorted values:
    result = lerp(sorted[lo], sorted[hi], gamma) with numpy's own arithmetic (:func:`numpy_lerp`)."""
    virtual = (n - 1) * float(quantile)
    lo = int(np.floor(virtual))
    gamma = float(virtual - np.floor(virtual))
    if virtual >= n - 1:
        return n - 1, n - 1, gamma
    return lo, lo + 1, gamma


def numpy_lerp(a, b, t: float):
    """numpy's quantile interpolation (bit-identical): ``a + (b − a)·t``, or ``b − (b − a)(1 − t)`` for t ≥ ½."""
    diff = np.asarray(b, dtype=np.float64) - a
    return b - diff * (1 - t) if t >= 0.5 else a + diff * t


def _check_footprint(footprint, ndim: int) -> np.ndarray:
    fp = np.asarray(footprint, dtype=bool)
    if fp.ndim != ndim:
        raise ValueError(f"footprint must have {ndim} dimensions like power, got shape {fp.shape}")
    if any(s % 2 == 0 for s in fp.shape):
        raise ValueError(f"footprint must have odd size on every axis (centred), got shape {fp.shape}")
    if not fp.any():
        raise ValueError("footprint has no training cells")
    return fp


def os_cfar(power, *, guard_cells=None, train_cells=None, quantile: float = 0.98, scale: float = 1.0,
            footprint: np.ndarray | None = None, mode: str = "mirror", cval: float = 0.0,
            engine: str = "auto") -> np.ndarray:
    """Ordered-statistic CFAR threshold ``scale · quantile_q(training cells)``, exact.

    The quantile equals ``np.quantile(training_cells, quantile, method="linear")`` bit for bit.

    Args:
        power: N-d linear power (float64 computation).
        guard_cells, train_cells: per-axis half-widths (or ``footprint``).
        quantile: in [0, 1]; the devkit uses ``1 − 0.02 = 0.98``.
        scale: multiplier of the order statistic (> 0; the devkit uses 1).
        footprint: optional explicit boolean training footprint (odd shape, centred); numpy engine.
        mode: boundary mode; the devkit uses ``"skip"`` (border cells never tested).
        engine: ``"numba"`` (sliding rank histogram; ndim ≤ 3), ``"numpy"`` (blocked gather +
            partition), or ``"auto"`` (numba when installed and applicable).

    Returns:
        float64 threshold, same shape as ``power`` (``+inf`` for untested cells with ``mode="skip"``).
    """
    x = _as_power(power)
    _check_mode(mode)
    if not 0.0 <= float(quantile) <= 1.0:
        raise ValueError(f"quantile must be in [0, 1], got {quantile!r}")
    scale = _positive(scale, "scale")
    if engine not in OS_ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose one of {list(OS_ENGINES)}")
    if footprint is not None:
        fp = _check_footprint(footprint, x.ndim)
        margins = [s // 2 for s in fp.shape]
        if engine == "numba":
            raise ValueError("engine='numba' supports guard/train boxes only, not an explicit footprint")
        engine = "numpy"
    else:
        guard, train, _ = _window(x, guard_cells, train_cells)
        fp = None
        margins = [g + t for g, t in zip(guard, train)]
        fits = x.ndim <= 3 and num_training_cells(guard, train) <= _NUMBA_MAX_TRAIN
        if engine == "auto":
            engine = "numba" if (numba_available() and fits) else "numpy"
        if engine == "numba" and not fits:
            raise ValueError(f"engine='numba' supports up to 3 dimensions and {_NUMBA_MAX_TRAIN} training cells")
        if engine == "numba" and not numba_available():
            raise ValueError("engine='numba' needs the numba package (pip install numba)")
    # The padded array: every output cell then has its whole window inside it.
    if mode == "skip":
        padded = x
        out_slices = _interior(x.shape, margins)
        if any(n - 2 * m <= 0 for n, m in zip(x.shape, margins)):
            return np.full(x.shape, np.inf)
    else:
        kw = {"constant_values": cval} if mode == "constant" else {}
        padded = np.pad(x, [(m, m) for m in margins], mode=_NP_PAD_MODE[mode], **kw)
        out_slices = tuple(slice(0, n) for n in x.shape)
    if engine == "numba":
        q = _os_numba(padded, guard, train, float(quantile))
    else:
        if fp is None:
            fp = window_mask(guard, train)
        q = _os_numpy(padded, fp, float(quantile))
    thr = np.full(x.shape, np.inf)
    thr[out_slices] = q * scale if scale != 1.0 else q
    return thr


def _os_numpy(padded: np.ndarray, footprint: np.ndarray, quantile: float, block_elems: int = 4_000_000) -> np.ndarray:
    """Exact OS quantile at every cell whose footprint lies inside ``padded`` (valid correlation)."""
    from numpy.lib.stride_tricks import sliding_window_view

    n = int(footprint.sum())
    lo, hi, gamma = quantile_positions(n, quantile)
    windows = sliding_window_view(padded, footprint.shape)  # (*out_shape, *fp.shape), a view
    out_shape = windows.shape[:padded.ndim]
    flat_offsets = np.flatnonzero(footprint.ravel())
    out = np.empty(out_shape)
    per_block = max(1, block_elems // footprint.size)
    for idx in np.ndindex(*out_shape[:-1]):
        row = windows[idx]  # (L, *fp.shape) view along the last axis
        for s in range(0, row.shape[0], per_block):
            e = min(row.shape[0], s + per_block)
            vals = row[s:e].reshape(e - s, -1)[:, flat_offsets]  # (B, N) copy
            part = np.partition(vals, (lo, hi) if hi != lo else lo, axis=1)
            out[idx + (slice(s, e),)] = numpy_lerp(part[:, lo], part[:, hi], gamma)
    return out


def _os_numba(padded: np.ndarray, guard, train, quantile: float) -> np.ndarray:
    from denserradar.cfar._os_numba import os_rank_kernel

    nd = padded.ndim
    g3 = (0,) * (3 - nd) + tuple(guard)
    t3 = (0,) * (3 - nd) + tuple(train)
    p3 = padded.reshape((1,) * (3 - nd) + padded.shape)
    # Slide along the axis where the window is longest: each move then touches the smallest planes
    # (ties: the longest array axis, fewer row starts). The kernel slides along its last axis.
    slide = max(range(3), key=lambda k: (g3[k] + t3[k], p3.shape[k]))
    perm = [k for k in range(3) if k != slide] + [slide]
    p3 = p3.transpose(perm)
    g3 = tuple(g3[k] for k in perm)
    t3 = tuple(t3[k] for k in perm)
    values, ranks = np.unique(p3, return_inverse=True)
    ranks = ranks.reshape(p3.shape).astype(np.int32)
    n = int(np.prod([2 * (g + t) + 1 for g, t in zip(g3, t3)]) - np.prod([2 * g + 1 for g in g3]))
    lo, hi, gamma = quantile_positions(n, quantile)
    m = [g + t for g, t in zip(g3, t3)]
    out_shape = tuple(s - 2 * mm for s, mm in zip(p3.shape, m))
    out_a = np.empty(out_shape, dtype=np.int32)
    out_b = np.empty(out_shape, dtype=np.int32)
    n_ranks = int(values.size)
    shift = max(4, int(math.log2(max(2, math.isqrt(n_ranks)))) - 2)  # coarse bins of 2**shift ranks
    from_top = lo >= n / 2
    if from_top:  # k-th largest, 0-based: hi is the smaller k
        k_small, k_large = n - 1 - hi, n - 1 - lo
    else:
        k_small, k_large = lo, hi
    n_rows = out_shape[0] * out_shape[1]
    ranks_t = np.ascontiguousarray(ranks.transpose(2, 0, 1))  # (X, Z, Y): one x-plane contiguous
    args = (ranks_t, n_ranks, shift, m[0], m[1], m[2], g3[0], g3[1], g3[2], k_small, k_large, from_top)
    threads = max(1, min(n_rows, _threads(8)))
    if threads == 1 or n_rows * out_shape[2] < 20_000:
        os_rank_kernel(*args, 0, n_rows, out_a, out_b)
    else:  # the kernel releases the GIL: rows in parallel threads, each with its own histograms
        from concurrent.futures import ThreadPoolExecutor

        bounds = [(i * n_rows // threads, (i + 1) * n_rows // threads) for i in range(threads)]
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="cfar-os") as pool:
            list(pool.map(lambda b: os_rank_kernel(*args, b[0], b[1], out_a, out_b), bounds))
    r_lo, r_hi = (out_b, out_a) if from_top else (out_a, out_b)
    q = numpy_lerp(values[r_lo], values[r_hi], gamma).transpose(np.argsort(perm))
    return q.reshape(q.shape[3 - nd:])


# ---------------------------------------------------------------------------------------------- score
def cfar_score(power, threshold) -> np.ndarray:
    """``power / threshold`` (float64): > 1 ⇔ detected at the design setting; ``inf`` where the threshold
    is 0 and power > 0, 0 where untested (threshold ``inf``) or power is 0."""
    p = np.asarray(power, dtype=np.float64)
    t = np.asarray(threshold, dtype=np.float64)
    if p.shape != t.shape:
        raise ValueError(f"power {p.shape} and threshold {t.shape} shapes differ")
    with np.errstate(divide="ignore", invalid="ignore"):
        s = p / t
    s[(t == 0) & (p == 0)] = 0.0
    s[~np.isfinite(t)] = 0.0
    return s


__all__ = [
    "BOUNDARY_MODES",
    "box_sum",
    "ca_alpha",
    "ca_cfar",
    "ca_pfa",
    "cfar_score",
    "go_cfar",
    "go_so_cfar",
    "num_training_cells",
    "numba_available",
    "numpy_lerp",
    "os_cfar",
    "os_pfa",
    "quantile_positions",
    "check_cfar_settings",
    "set_cfar_threads",
    "so_cfar",
    "so_go_pfa",
    "training_sum",
    "window_mask",
]
