"""Evaluation of point clouds of any method against the dense ground truth (the paper's protocol).

Inputs (``docs/contracts.md``):

* ``GT_DIR/meta.json`` (``grid`` = fine grid, ``native_grid``), ``GT_DIR/<seq>/<RRRRR>.npz`` with
  ``occupied`` ``(M, 3)`` fine-grid (range, elevation, azimuth) indices; optional
  ``GT_DIR/<seq>/stitched/<RRRRR>.pcd``. GT points are the voxel centres
  ``fine_grid.index_to_cartesian(occupied)`` (default, as the official code) or the stitched points.
* ``PRED_DIR/<seq>/<RRRRR>.npy`` float32 ``(N, K)`` with the column names in ``PRED_DIR/columns.json``
  (``x, y, z`` required, ``score`` where the method has one).

Protocol:

1. Frames = the GT frames (or a given subset). A missing prediction counts as an empty prediction
   and is reported; a corrupt prediction or GT file drops that frame for every method (so all
   methods are scored on the same frames) and is reported (``strict=True`` raises instead). Files
   are checked before the thresholds are solved (GT indices, prediction shapes and scores); a
   problem found only while scoring (NaN coordinates, a garbled stitched PCD) drops the frame from
   the scores but not from the threshold solve.
2. Budgets (K-Radar points/frame, default 5k/10k/20k/50k) are scaled to the dataset's native grid
   with :func:`~denserradar.metrics.budget.scale_budgets` (``budget · R·E·A / (256·37·107)``).
3. Per method and budget, :func:`~denserradar.metrics.budget.threshold_for_budget` finds the score
   threshold giving that mean points/frame over the frames; an operating point whose achieved mean
   is off by more than ``budget_tolerance`` (a method without enough candidates, or without a score)
   is flagged ``within_tolerance=False``.
4. RPCD/RPCA at each budget threshold and along a sweep of thresholds (the RPCD–RPCA curve), per
   frame; aggregated as the mean of per-frame values (undefined frames excluded and counted,
   see :mod:`denserradar.metrics.pointcloud`) and pooled (Σ numerators / Σ denominators).

Per-frame counts are cached in ``OUT/cache/`` keyed by the config, the thresholds and the input
files, so a rerun only recomputes what changed; an ``OUT`` written with another config is refused
(``overwrite=True`` clears it).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import shutil
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from denserradar.errors import ConfigError, DataFormatError, DenserRadarError, MissingDataError
from denserradar.geometry.grid import RadarGrid
from denserradar.io.types import FrameKey
from denserradar.metrics.budget import scale_budgets, threshold_for_budget
from denserradar.metrics.config import EvalConfig
from denserradar.metrics.neighbours import GTIndex, match_scores
from denserradar.metrics.occupancy import CartesianGrid
from denserradar.metrics.pointcloud import (
    as_points,
    band_index,
    band_label,
    build_tree,
    f_score_from,
    nearest_distance,
)

CACHE_VERSION = 1


# ====================================================================== inputs
@dataclass(frozen=True)
class GroundTruth:
    """An opened GT_DIR: its fine and native grids and the frames it holds."""

    root: Path
    fine_grid: RadarGrid
    native_grid: RadarGrid
    frames: tuple[FrameKey, ...]
    meta: dict

    def frame_path(self, key: FrameKey) -> Path:
        return self.root / key.sequence / f"{key.stem}.npz"

    def stitched_path(self, key: FrameKey) -> Path:
        return self.root / key.sequence / "stitched" / f"{key.stem}.pcd"

    def load_points(self, key: FrameKey, *, source: str = "voxels") -> np.ndarray:
        """``(M, 3)`` float64 GT points of one frame (radar frame, m).

        ``source="voxels"``: centres of the occupied fine-grid voxels; ``"stitched"``: the stitched
        LiDAR cloud. Raises :class:`DataFormatError` / :class:`MissingDataError` naming the file.
        """
        if source == "voxels":
            return self.fine_grid.index_to_cartesian(self.load_occupied(key))
        if source == "stitched":
            return _read_pcd_xyz(self.stitched_path(key))
        raise ValueError(f"source must be 'voxels' or 'stitched', got {source!r}")

    def load_occupied(self, key: FrameKey) -> np.ndarray:
        """``(M, 3)`` int occupied fine-grid indices, validated against the fine grid."""
        path = self.frame_path(key)
        if not path.is_file():
            raise MissingDataError(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                if "occupied" not in z.files:
                    raise DataFormatError(path, f"no 'occupied' array (has {sorted(z.files)})")
                occ = np.asarray(z["occupied"])
        except DenserRadarError:
            raise
        except Exception as exc:  # zipfile / numpy raise several types on truncated files
            raise DataFormatError(path, f"cannot read npz ({exc})") from exc
        if occ.ndim != 2 or occ.shape[1] != 3 or not np.issubdtype(occ.dtype, np.integer):
            raise DataFormatError(path, f"'occupied' must be (M, 3) integers, got {occ.shape} {occ.dtype}")
        shape = np.array(self.fine_grid.spatial_shape)
        if occ.size and (occ.min() < 0 or np.any(occ.max(axis=0) >= shape)):
            raise DataFormatError(path, f"'occupied' indices outside the fine grid {tuple(shape)}")
        return occ.astype(np.int64)


def _read_pcd_xyz(path: Path) -> np.ndarray:
    if not path.is_file():
        raise MissingDataError(path, "stitched GT cloud not found (run gt with stitched output, or use voxels)")
    from denserradar.io.pcd import read_pcd

    pts = np.asarray(read_pcd(path).points, dtype=np.float64)  # LidarScan: x, y, z first
    if pts.ndim != 2 or pts.shape[1] < 3 or not np.all(np.isfinite(pts[:, :3])):
        raise DataFormatError(path, f"expected finite (N, >=3) x y z points, got {pts.shape}")
    return pts[:, :3]


def parse_frame_keys(frames: Iterable[FrameKey | str]) -> list[FrameKey]:
    """Frame keys from ``FrameKey`` objects or ``"seq/RRRRR"`` strings."""
    return [f if isinstance(f, FrameKey) else FrameKey.parse(f) for f in frames]


def open_ground_truth(gt_dir: str | Path, *, frames: Iterable[FrameKey | str] | None = None) -> GroundTruth:
    """Open ``GT_DIR``: grids from ``meta.json`` and the frames present (or the requested ones)."""
    root = Path(gt_dir)
    meta_path = root / "meta.json"
    if not meta_path.is_file():
        raise MissingDataError(meta_path, "GT_DIR has no meta.json (is this a `denserradar gt` output?)")
    try:
        meta = json.loads(meta_path.read_text())
        fine = RadarGrid.from_dict(meta["grid"])
        native = RadarGrid.from_dict(meta["native_grid"]) if "native_grid" in meta else None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise DataFormatError(meta_path, f"invalid GT meta.json ({exc!r})") from exc
    if native is None:
        raise DataFormatError(meta_path, "meta.json has no 'native_grid' (needed to scale the budgets)")
    present = sorted(
        (FrameKey(p.parent.name, int(p.stem)) for p in root.glob("*/*.npz") if p.stem.isdigit()),
        key=lambda k: (k.sequence, k.radar_index))
    if frames is not None:
        wanted = parse_frame_keys(frames)
        have = set(present)
        absent = [str(k) for k in wanted if k not in have]
        if absent:
            raise MissingDataError(root, f"requested frames not in GT_DIR: {absent[:5]}"
                                   + (" ..." if len(absent) > 5 else ""))
        present = wanted
    if not present:
        raise MissingDataError(root, "no GT frames (<seq>/<RRRRR>.npz) found")
    return GroundTruth(root, fine, native, tuple(present), meta)


@dataclass(frozen=True)
class PredictionSet:
    """One method's PRED_DIR: the column layout from ``columns.json``."""

    name: str
    root: Path
    columns: tuple[str, ...]
    score_column: str | None

    @property
    def has_score(self) -> bool:
        return self.score_column is not None

    def path(self, key: FrameKey) -> Path:
        return self.root / key.sequence / f"{key.stem}.npy"

    def _array(self, key: FrameKey, *, mmap: bool) -> np.ndarray | None:
        path = self.path(key)
        if not path.is_file():
            return None
        try:
            arr = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
        except Exception as exc:
            raise DataFormatError(path, f"cannot read npy ({exc})") from exc
        if arr.ndim != 2 or arr.shape[1] != len(self.columns):
            raise DataFormatError(path, f"expected (N, {len(self.columns)}) for columns {list(self.columns)}, "
                                  f"got {arr.shape}")
        return arr

    def load_scores(self, key: FrameKey) -> np.ndarray | None:
        """``(N,)`` float32 scores of a frame (ones without a score column); ``None`` if absent."""
        arr = self._array(key, mmap=True)
        if arr is None:
            return None
        if not self.has_score:
            return np.ones(len(arr), dtype=np.float32)
        scores = np.array(arr[:, self.columns.index(self.score_column)], dtype=np.float32)
        if not np.all(np.isfinite(scores)):
            raise DataFormatError(self.path(key), "score column contains NaN or inf")
        return scores

    def load(self, key: FrameKey) -> tuple[np.ndarray, np.ndarray] | None:
        """``((N, 3) xyz float64 m, (N,) score)`` of a frame; ``None`` if the file is absent."""
        arr = self._array(key, mmap=False)
        if arr is None:
            return None
        cols = [self.columns.index(c) for c in ("x", "y", "z")]
        xyz = np.asarray(arr[:, cols], dtype=np.float64)
        if not np.all(np.isfinite(xyz)):
            raise DataFormatError(self.path(key), "x, y, z contain NaN or inf")
        scores = (np.asarray(arr[:, self.columns.index(self.score_column)], dtype=np.float64)
                  if self.has_score else np.ones(len(arr)))
        if not np.all(np.isfinite(scores)):
            raise DataFormatError(self.path(key), "score column contains NaN or inf")
        return xyz, scores


def open_predictions(name: str, pred_dir: str | Path) -> PredictionSet:
    """Open a PRED_DIR: ``columns.json`` must name ``x``, ``y``, ``z``; the score column is the one
    named by its ``"score"`` entry, else a column called ``score``, else none (all points kept)."""
    root = Path(pred_dir)
    path = root / "columns.json"
    if not root.is_dir():
        raise MissingDataError(root, f"prediction folder of method {name!r} not found")
    if not path.is_file():
        raise MissingDataError(path, f"PRED_DIR of method {name!r} has no columns.json")
    try:
        info = json.loads(path.read_text())
        columns = tuple(str(c) for c in info["columns"])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise DataFormatError(path, f"invalid columns.json ({exc!r})") from exc
    missing = [c for c in ("x", "y", "z") if c not in columns]
    if missing:
        raise DataFormatError(path, f"columns {missing} missing from {list(columns)}")
    score = info.get("score_column") or ("score" if "score" in columns else None)
    if isinstance(info.get("score"), str) and info["score"] in columns:
        score = info["score"]
    return PredictionSet(name, root, columns, score)


# ====================================================================== results
@dataclass
class OperatingPoint:
    """One method at one score threshold, aggregated over the frames."""

    threshold: float
    mean_points: float
    rpcd_mean: float
    rpca_mean: float
    rpcd_pooled: float
    rpca_pooled: float
    n_frames_rpcd_undefined: int
    n_frames_rpca_undefined: int


@dataclass
class EvalResult:
    """Everything ``evaluate_methods`` computed.

    Attributes:
        methods: method names in input order.
        budgets: effective (scaled) budgets, points/frame.
        frames: the evaluated frames.
        budget_points: ``[method][budget]`` → dict with ``threshold``, ``mean_points``,
            ``within_tolerance``, ``rpcd``/``rpca`` (table aggregate), both aggregates, extras.
        curves: ``[method]`` → operating points sorted by threshold (the RPCD–RPCA curve).
        range_bands: ``[method][budget]`` → one dict per band (pooled counts and ratios).
        per_frame: one dict per (method, budget, frame) (the CSV rows).
        missing_predictions: ``[method]`` → frames with no prediction file (scored as empty).
        skipped_frames: ``(frame, reason)`` dropped for all methods.
    """

    methods: list[str]
    budgets: list[int]
    frames: list[FrameKey]
    budget_points: dict[str, dict[int, dict]]
    curves: dict[str, list[OperatingPoint]]
    range_bands: dict[str, dict[int, list[dict]]]
    per_frame: list[dict]
    missing_predictions: dict[str, list[str]]
    skipped_frames: list[tuple[str, str]]
    config: EvalConfig
    out_dir: Path | None = None
    figures: list[Path] = field(default_factory=list)

    def table(self) -> dict[str, dict[int, tuple[float, float]]]:
        """``[method][budget] → (rpcd, rpca)`` for :func:`denserradar.report.tables.markdown_table`."""
        return {m: {b: (p["rpcd"], p["rpca"]) for b, p in pts.items()} for m, pts in self.budget_points.items()}

    def flagged(self) -> set[tuple[str, int]]:
        """``(method, budget)`` pairs outside the budget tolerance (marked † in tables)."""
        return {(m, b) for m, bs in self.off_tolerance().items() for b in bs}

    def off_tolerance(self) -> dict[str, list[int]]:
        """``[method]`` → budgets whose achieved mean points/frame is outside the tolerance."""
        return {m: [b for b, p in pts.items() if not p["within_tolerance"]] for m, pts in self.budget_points.items()}


# ====================================================================== per-frame kernel
def _nan_if_empty(num: float, den: float) -> float:
    return float(num) / float(den) if den > 0 else float("nan")


def score_frame(gt_xyz: np.ndarray, pred_xyz: np.ndarray, pred_score: np.ndarray,
                thresholds: Sequence[float], *, budget_thresholds: Sequence[float] = (),
                delta_density_m: float = 0.3, delta_accuracy_m: float = 0.5,
                band_edges_m: Sequence[float] = (0.0, 20.0, 40.0, 80.0), extra_metrics: bool = True,
                fscore_delta_m: float = 0.5, occupancy_grid: CartesianGrid | None = None, chamfer: bool = False,
                index: GTIndex | None = None, engine: str = "auto", workers: int = -1) -> dict[str, np.ndarray]:
    """Counts of one frame at every threshold of a sweep (the inputs of every aggregate).

    Args:
        gt_xyz: ``(M, 3)`` GT points (m); pred_xyz ``(N, 3)`` candidates (m), pred_score ``(N,)``.
        thresholds: ``(T,)`` strictly increasing score thresholds (keep ``score > s``).
        budget_thresholds: thresholds (a subset of ``thresholds``) where F-score, occupancy IoU
            (``extra_metrics``) and the Chamfer distance (``chamfer``, exact and slow) are computed too.
        band_edges_m: range band edges; bands ``[e_i, e_{i+1})``, the last open-ended.
        index: optional prebuilt :class:`GTIndex` of ``gt_xyz`` (shared by the methods of a frame).
        engine: neighbour search of RPCD/RPCA (:mod:`denserradar.metrics.neighbours`).

    Returns:
        dict of arrays: ``n_gt`` ``()``, ``n_pred``/``n_pred_accurate``/``n_gt_covered`` ``(T,)``,
        ``band_n_gt`` ``(B,)``, ``band_n_pred``/``band_n_pred_accurate``/``band_n_gt_covered`` ``(T, B)``,
        ``chamfer_m``/``fscore``/``iou`` ``(T,)`` (``nan`` where not computed or undefined).
    """
    thr = np.asarray(thresholds, dtype=np.float64)
    bands = list(zip(band_edges_m, list(band_edges_m[1:]) + [np.inf]))
    nb, nt = len(bands), len(thr)
    gt_xyz, pred_xyz = as_points(gt_xyz, "gt_xyz"), as_points(pred_xyz, "pred_xyz")
    pred_score = np.asarray(pred_score, dtype=np.float64)
    if index is None:
        index = GTIndex(gt_xyz)
    gt_band = band_index(gt_xyz, bands)
    pred_band = band_index(pred_xyz, bands)
    # one search for the whole sweep: a candidate's accuracy does not depend on the threshold, and
    # each GT point's best covering score tells at which thresholds it is covered
    best, accurate = match_scores(index, pred_xyz, pred_score, delta_density_m=delta_density_m,
                                  delta_accuracy_m=delta_accuracy_m, engine=engine, workers=workers)
    levels = np.searchsorted(thr, best, side="left")  # covered at s_t iff levels > t
    kept = pred_score[None, :] > thr[:, None]  # (T, N)
    out = {
        "n_gt": np.array(len(gt_xyz)),
        "n_pred": kept.sum(1),
        "n_pred_accurate": (kept & accurate[None, :]).sum(1),
        "n_gt_covered": (levels[None, :] > np.arange(nt)[:, None]).sum(1),
        "band_n_gt": np.array([np.count_nonzero(gt_band == b) for b in range(nb)]),
        "band_n_pred": np.stack([(kept & (pred_band == b)).sum(1) for b in range(nb)], 1),
        "band_n_pred_accurate": np.stack([(kept & accurate & (pred_band == b)).sum(1) for b in range(nb)], 1),
        "band_n_gt_covered": np.stack([((levels[None, :] > np.arange(nt)[:, None]) & (gt_band == b)).sum(1)
                                       for b in range(nb)], 1),
    }
    chamfer_m = np.full(nt, np.nan)
    fscore = np.full(nt, np.nan)
    iou = np.full(nt, np.nan)
    if extra_metrics and budget_thresholds:
        grid = occupancy_grid or CartesianGrid()
        gt_keys = grid.voxel_keys(gt_xyz)
        # F-score: precision and recall at fscore_delta_m for every threshold from one search
        best_f, acc_f = match_scores(index, pred_xyz, pred_score, delta_density_m=fscore_delta_m,
                                     delta_accuracy_m=fscore_delta_m, engine=engine, workers=workers)
        d_pred = nearest_distance(pred_xyz, index.tree, workers=workers) if chamfer else None
        for s in budget_thresholds:
            t = int(np.searchsorted(thr, s))
            sel = kept[t]
            if len(gt_xyz) and sel.any():
                fscore[t] = f_score_from(np.mean(acc_f[sel]), np.mean(best_f > s))
                if chamfer:  # exact, unbounded nearest distances both ways (the slow part)
                    d_gt = nearest_distance(gt_xyz, build_tree(pred_xyz[sel]), workers=workers)
                    chamfer_m[t] = d_pred[sel].mean() + d_gt.mean()
            pk = grid.voxel_keys(pred_xyz[sel])
            union = np.union1d(pk, gt_keys).size
            iou[t] = np.intersect1d(pk, gt_keys, assume_unique=True).size / union if union else np.nan
    out.update(chamfer_m=chamfer_m, fscore=fscore, iou=iou)
    return out


# ====================================================================== the evaluation
def _curve_targets(mean_candidates: float, budgets: Sequence[int], n: int) -> list[float]:
    """Log-spaced points/frame targets for the curve: from 1/20 of the smallest budget up to the
    mean number of candidates (every operating point the method's candidates allow)."""
    hi = max(mean_candidates, 1.0)
    lo = max(min(min(budgets) / 20.0, hi / 100.0), 1.0)
    if hi <= lo:
        return [hi]
    return list(np.geomspace(lo, hi, n))


def _file_fingerprint(path: Path) -> str:
    try:
        st = path.stat()
        return f"{st.st_size}:{st.st_mtime_ns}"
    except FileNotFoundError:
        return "absent"


def _cache_key(*parts: str) -> str:
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:24]


def _load_cache(path: Path, key: str) -> dict | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["cache_key"]) != key:
                return None
            return {k: z[k] for k in z.files if k != "cache_key"}
    except Exception:  # a damaged cache entry is recomputed, never trusted
        return None


def evaluate_methods(gt_dir: str | Path, preds: Mapping[str, str | Path], out_dir: str | Path | None, *,
                     budgets: Sequence[int] | None = None, config: EvalConfig | None = None,
                     frames: Iterable[FrameKey | str] | None = None, strict: bool = False,
                     overwrite: bool = False, figure_frames: int = 1, progress: bool = False) -> EvalResult:
    """Score every method's point clouds at the fixed point budgets and along the RPCD–RPCA curve.

    Args:
        gt_dir: the dense GT folder (``denserradar gt`` output).
        preds: ``{method name: PRED_DIR}``, in table order.
        out_dir: results folder (config, CSV, JSON, Markdown, PNG); ``None`` computes only.
        budgets: K-Radar-grid budgets (points/frame), overriding ``config.budgets``; scaled to the
            native grid unless ``config.scale_budgets`` is off.
        config: evaluation settings (defaults: :class:`EvalConfig`).
        frames: subset of GT frames (``FrameKey`` or ``"seq/RRRRR"``); default all GT frames.
        strict: raise on the first bad file instead of dropping the frame.
        overwrite: clear an ``out_dir`` written with another config instead of refusing it.
        figure_frames: number of frames that get a qualitative BEV figure (0: none).
        progress: show a tqdm bar (frames).

    Returns:
        :class:`EvalResult`.
    """
    cfg = (config or EvalConfig()).model_copy(deep=True)
    if budgets is not None:
        cfg.budgets = list(budgets)
    if not preds:
        raise ValueError("at least one method (name → PRED_DIR) is needed")
    from denserradar.config import config_hash

    gt = open_ground_truth(gt_dir, frames=frames)
    methods = {name: open_predictions(name, path) for name, path in preds.items()}
    eff_budgets = scale_budgets(cfg.budgets, gt.native_grid) if cfg.scale_budgets else list(cfg.budgets)
    eff_budgets = sorted(set(eff_budgets))
    chash = config_hash(cfg)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        _prepare_out_dir(out, chash, overwrite=overwrite)

    # ---- pass 1: scores only (memory: float32 per candidate), to solve the thresholds
    skipped: dict[FrameKey, str] = {}
    missing: dict[str, list[str]] = {m: [] for m in methods}
    scores: dict[str, dict[FrameKey, np.ndarray]] = {m: {} for m in methods}
    for key in gt.frames:
        try:
            gt.load_occupied(key) if cfg.gt_points == "voxels" else _check_file(gt.stitched_path(key))
            for name, ps in methods.items():
                s = ps.load_scores(key)
                if s is None:
                    missing[name].append(str(key))
                    s = np.zeros(0, dtype=np.float32)
                scores[name][key] = s
        except DenserRadarError as exc:
            if strict:
                raise
            skipped[key] = str(exc)
    keys = [k for k in gt.frames if k not in skipped]
    for name in methods:
        missing[name] = [f for f in missing[name] if FrameKey(*_split_key(f)) not in skipped]
    if not keys:
        raise DataFormatError(gt.root, "every frame was skipped: " + "; ".join(list(skipped.values())[:3]))

    # ---- thresholds per method: budgets + curve sweep
    budget_thr: dict[str, dict[int, float]] = {}
    sweep: dict[str, np.ndarray] = {}
    for name, ps in methods.items():
        frame_scores = [scores[name][k] for k in keys]
        if ps.has_score:
            budget_thr[name] = {b: threshold_for_budget(frame_scores, b) for b in eff_budgets}
            mean_cand = float(np.mean([len(s) for s in frame_scores]))
            curve_thr = [threshold_for_budget(frame_scores, t) for t in _curve_targets(mean_cand, eff_budgets,
                                                                                        cfg.curve_points)]
        else:
            budget_thr[name] = {b: -np.inf for b in eff_budgets}
            curve_thr = []
        sweep[name] = np.unique(np.array(list(budget_thr[name].values()) + curve_thr, dtype=np.float64))
    del scores

    # ---- pass 2: per-frame counts (cached)
    occ_grid = CartesianGrid(cfg.occupancy_voxel_m, *cfg.occupancy_extent_m)
    counts: dict[str, dict[FrameKey, dict]] = {m: {} for m in methods}
    iterator = keys
    if progress:
        from tqdm import tqdm

        iterator = tqdm(keys, desc="evaluate", unit="frame")
    for key in iterator:
        gt_src = gt.frame_path(key) if cfg.gt_points == "voxels" else gt.stitched_path(key)
        todo, cache_paths = {}, {}
        for name, ps in methods.items():
            ck = _cache_key(str(CACHE_VERSION), chash, str(key), _file_fingerprint(gt_src),
                            _file_fingerprint(ps.path(key)), str(ps.root.resolve()), sweep[name].tobytes().hex())
            cp = out / "cache" / name / key.sequence / f"{key.stem}.npz" if out is not None else None
            cached = _load_cache(cp, ck) if cp is not None else None
            if cached is not None:
                counts[name][key] = cached
            else:
                todo[name], cache_paths[name] = ck, cp
        if not todo:
            continue
        try:
            gt_xyz = gt.load_points(key, source=cfg.gt_points)
            gt_index = GTIndex(gt_xyz)
            for name, ck in todo.items():
                loaded = methods[name].load(key)
                pxyz, pscore = loaded if loaded is not None else (np.zeros((0, 3)), np.zeros(0))
                res = score_frame(gt_xyz, pxyz, pscore, sweep[name],
                                  budget_thresholds=list(budget_thr[name].values()),
                                  delta_density_m=cfg.delta_density_m, delta_accuracy_m=cfg.delta_accuracy_m,
                                  band_edges_m=cfg.range_band_edges_m, extra_metrics=cfg.extra_metrics,
                                  fscore_delta_m=cfg.fscore_delta_m, occupancy_grid=occ_grid,
                                  chamfer=cfg.chamfer,
                                  index=gt_index, engine=cfg.engine, workers=cfg.workers)
                counts[name][key] = res
                if cache_paths[name] is not None:
                    from denserradar.io.atomic import save_npz

                    save_npz(cache_paths[name], compressed=False, cache_key=np.array(ck), **res)
        except DenserRadarError as exc:
            if strict:
                raise
            skipped[key] = str(exc)
    keys = [k for k in keys if k not in skipped]
    for name in methods:
        counts[name] = {k: v for k, v in counts[name].items() if k in set(keys)}
        missing[name] = [f for f in missing[name] if FrameKey(*_split_key(f)) not in skipped]
    if not keys:
        raise DataFormatError(gt.root, "every frame was skipped: " + "; ".join(list(skipped.values())[:3]))

    result = _aggregate(cfg, list(methods), eff_budgets, keys, counts, budget_thr, sweep, missing,
                        sorted(((str(k), r) for k, r in skipped.items())))
    if out is not None:
        result.out_dir = out
        result.figures = _write_figures(result, gt, methods, budget_thr, out, figure_frames=figure_frames)
        write_results(result, out, gt_dir=gt.root, preds={m: methods[m].root for m in methods}, config_hash=chash)
    return result


def _split_key(s: str) -> tuple[str, int]:
    seq, _, idx = s.rpartition("/")
    return seq, int(idx)


def _check_file(path: Path) -> None:
    if not path.is_file():
        raise MissingDataError(path)


def _prepare_out_dir(out: Path, chash: str, *, overwrite: bool) -> None:
    meta = out / "meta.json"
    if meta.is_file():
        try:
            old = json.loads(meta.read_text()).get("config_hash")
        except json.JSONDecodeError:
            old = None
        if old != chash:
            if not overwrite:
                raise ConfigError(f"{out}: results folder was written with another config (hash {old}, now "
                                  f"{chash}); choose another OUT or pass --overwrite")
            shutil.rmtree(out / "cache", ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    from denserradar.io.atomic import write_json

    write_json(meta, {"config_hash": chash, "complete": False})


def _aggregate(cfg: EvalConfig, methods: list[str], budgets: list[int], keys: list[FrameKey],
               counts: dict[str, dict[FrameKey, dict]], budget_thr: dict[str, dict[int, float]],
               sweep: dict[str, np.ndarray], missing: dict[str, list[str]],
               skipped: list[tuple[str, str]]) -> EvalResult:
    bands = cfg.range_bands()
    budget_points: dict[str, dict[int, dict]] = {}
    curves: dict[str, list[OperatingPoint]] = {}
    band_rows: dict[str, dict[int, list[dict]]] = {}
    per_frame: list[dict] = []
    for name in methods:
        c = [counts[name][k] for k in keys]
        n_gt = np.array([x["n_gt"] for x in c], dtype=np.float64)  # (F,)
        n_pred = np.stack([x["n_pred"] for x in c]).astype(np.float64)  # (F, T)
        n_acc = np.stack([x["n_pred_accurate"] for x in c]).astype(np.float64)
        n_cov = np.stack([x["n_gt_covered"] for x in c]).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            rpcd_f = np.where(n_gt[:, None] > 0, n_cov / n_gt[:, None], np.nan)  # (F, T)
            rpca_f = np.where(n_pred > 0, n_acc / n_pred, np.nan)
        points = []
        for t, s in enumerate(sweep[name]):
            points.append(OperatingPoint(
                threshold=float(s), mean_points=float(n_pred[:, t].mean()),
                rpcd_mean=_nanmean(rpcd_f[:, t]), rpca_mean=_nanmean(rpca_f[:, t]),
                rpcd_pooled=_nan_if_empty(n_cov[:, t].sum(), n_gt.sum()),
                rpca_pooled=_nan_if_empty(n_acc[:, t].sum(), n_pred[:, t].sum()),
                n_frames_rpcd_undefined=int(np.isnan(rpcd_f[:, t]).sum()),
                n_frames_rpca_undefined=int(np.isnan(rpca_f[:, t]).sum())))
        curves[name] = points
        budget_points[name], band_rows[name] = {}, {}
        for b in budgets:
            s = budget_thr[name][b]
            t = int(np.searchsorted(sweep[name], s))
            op = points[t]
            extras = {k: _nanmean(np.array([x[k][t] for x in c], dtype=np.float64))
                      for k in ("chamfer_m", "fscore", "iou")}
            agg = cfg.table_aggregate
            budget_points[name][b] = {
                "threshold": op.threshold, "mean_points": op.mean_points,
                "within_tolerance": bool(abs(op.mean_points - b) <= cfg.budget_tolerance * b),
                "rpcd": op.rpcd_mean if agg == "mean" else op.rpcd_pooled,
                "rpca": op.rpca_mean if agg == "mean" else op.rpca_pooled,
                "rpcd_mean": op.rpcd_mean, "rpca_mean": op.rpca_mean,
                "rpcd_pooled": op.rpcd_pooled, "rpca_pooled": op.rpca_pooled,
                "n_frames_rpcd_undefined": op.n_frames_rpcd_undefined,
                "n_frames_rpca_undefined": op.n_frames_rpca_undefined, **extras}
            bn_gt = np.stack([x["band_n_gt"] for x in c]).sum(0)
            bn_pred = np.stack([x["band_n_pred"][t] for x in c]).sum(0)
            bn_acc = np.stack([x["band_n_pred_accurate"][t] for x in c]).sum(0)
            bn_cov = np.stack([x["band_n_gt_covered"][t] for x in c]).sum(0)
            band_rows[name][b] = [{"band": band_label(bd), "n_gt": int(bn_gt[i]), "n_gt_covered": int(bn_cov[i]),
                                   "n_pred": int(bn_pred[i]), "n_pred_accurate": int(bn_acc[i]),
                                   "rpcd": _nan_if_empty(bn_cov[i], bn_gt[i]),
                                   "rpca": _nan_if_empty(bn_acc[i], bn_pred[i])} for i, bd in enumerate(bands)]
            missing_set = set(missing[name])
            for k, x, fr_cd, fr_ca in zip(keys, c, rpcd_f[:, t], rpca_f[:, t]):
                per_frame.append({
                    "method": name, "budget": b, "sequence": k.sequence, "frame": k.stem,
                    "threshold": op.threshold, "n_gt": int(x["n_gt"]), "n_pred": int(x["n_pred"][t]),
                    "n_gt_covered": int(x["n_gt_covered"][t]), "n_pred_accurate": int(x["n_pred_accurate"][t]),
                    "rpcd": float(fr_cd), "rpca": float(fr_ca), "chamfer_m": float(x["chamfer_m"][t]),
                    "fscore": float(x["fscore"][t]), "iou": float(x["iou"][t]),
                    "prediction_missing": str(k) in missing_set})
    return EvalResult(methods=methods, budgets=budgets, frames=keys, budget_points=budget_points, curves=curves,
                      range_bands=band_rows, per_frame=per_frame, missing_predictions=missing,
                      skipped_frames=skipped, config=cfg)


def _nanmean(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=np.float64)
    ok = ~np.isnan(values)
    return float(values[ok].mean()) if ok.any() else float("nan")


# ====================================================================== writing
def _json_num(v):
    """``nan`` → ``None`` (JSON has no NaN); everything else unchanged."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        obj = obj.item()
    return _json_num(obj)


def write_results(result: EvalResult, out: Path, *, gt_dir: Path, preds: Mapping[str, Path],
                  config_hash: str) -> None:
    """Write ``config.yaml``, ``per_frame.csv``, ``curves.csv``, ``range_bands.csv``, ``table.md``
    (Table II), ``table_ablation.md`` (Table III, when ``ablation`` rows exist) and ``summary.json``."""
    from denserradar.config import save_config
    from denserradar.io.atomic import write_text
    from denserradar.report.tables import markdown_table

    save_config(result.config, out)
    write_text(out / "per_frame.csv", _csv(result.per_frame))
    curve_rows = [{"method": m, **{k: v for k, v in vars(p).items()}} for m, pts in result.curves.items() for p in pts]
    write_text(out / "curves.csv", _csv(curve_rows))
    band_rows = [{"method": m, "budget": b, **r} for m, per_b in result.range_bands.items()
                 for b, rows in per_b.items() for r in rows]
    write_text(out / "range_bands.csv", _csv(band_rows))
    notes = _table_notes(result)
    write_text(out / "table.md", markdown_table(result.table(), budgets=result.budgets, notes=notes,
                                                flagged=result.flagged()) + "\n")
    _write_summary(result, out, gt_dir=gt_dir, preds=preds, config_hash=config_hash)


def write_ablation_table(result: EvalResult, out: Path, rows: Sequence[str], *,
                         labels: Mapping[str, str] | None = None) -> Path:
    """Table III: the same table restricted to (and ordered as) the ablation ``rows``."""
    from denserradar.io.atomic import write_text
    from denserradar.report.tables import markdown_table

    unknown = [r for r in rows if r not in result.budget_points]
    if unknown:
        raise ValueError(f"ablation rows {unknown} are not evaluated methods {result.methods}")
    labels = labels or {}
    table = {labels.get(r, r): result.table()[r] for r in rows}
    flagged = {(labels.get(m, m), b) for m, b in result.flagged() if m in rows}
    path = Path(out) / "table_ablation.md"
    write_text(path, markdown_table(table, budgets=result.budgets, method_header="Variant",
                                    caption="Ablation study (RPCD/RPCA)", flagged=flagged,
                                    notes=[n for n in _table_notes(result)
                                           if not n.startswith("†") or n.split()[1] in rows]) + "\n")
    return path


def _table_notes(result: EvalResult) -> list[str]:
    notes = [f"RPCD/RPCA ({'mean of per-frame values' if result.config.table_aggregate == 'mean' else 'pooled'}) "
             f"over {len(result.frames)} frames; δd = {result.config.delta_density_m} m, "
             f"δa = {result.config.delta_accuracy_m} m; budgets in points/frame"
             + (" (scaled to the radar grid)." if result.config.scale_budgets else ".")]
    for m, bs in result.off_tolerance().items():
        for b in bs:
            p = result.budget_points[m][b]
            notes.append(f"† {m} at ∼{b}: {p['mean_points']:.0f} points/frame, outside "
                         f"±{100 * result.config.budget_tolerance:.0f} % (not enough candidates or no score).")
    return notes


def _write_summary(result: EvalResult, out: Path, *, gt_dir: Path, preds: Mapping[str, Path],
                   config_hash: str) -> None:
    from denserradar.io.atomic import write_json

    summary = {
        "gt_dir": str(gt_dir), "predictions": {m: str(p) for m, p in preds.items()},
        "config_hash": config_hash, "n_frames": len(result.frames), "budgets": result.budgets,
        "methods": {m: {"budgets": {str(b): p for b, p in result.budget_points[m].items()},
                        "missing_predictions": result.missing_predictions[m]} for m in result.methods},
        "skipped_frames": [{"frame": f, "reason": r} for f, r in result.skipped_frames],
        "figures": [str(p.relative_to(out)) for p in result.figures],
        "empty_set_convention": "a ratio with an empty denominator is undefined (null): excluded from "
                                "per-frame means and counted in n_frames_*_undefined",
    }
    write_json(out / "summary.json", _clean(summary))
    write_json(out / "meta.json", {"config_hash": config_hash, "complete": True,
                                   "config": result.config.model_dump(mode="json")})


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    if not rows:
        return ""
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()})
    return buf.getvalue()


def _short_count(n: int) -> str:
    return f"{n / 1000:g}k" if n >= 1000 else str(n)


def _pick_method(methods: Iterable[str], *needles: str) -> str | None:
    for needle in needles:
        for m in methods:
            if needle in m.lower().replace("-", "").replace("_", ""):
                return m
    return None


def _write_figures(result: EvalResult, gt: GroundTruth, methods: Mapping[str, PredictionSet],
                   budget_thr: dict[str, dict[int, float]], out: Path, *, figure_frames: int) -> list[Path]:
    """RPCD–RPCA curves, range-band bars and ``figure_frames`` BEV figures (GT | ours | CA-CFAR)."""
    from denserradar.report import figures

    fig_dir = out / "figures"
    agg = result.config.table_aggregate
    curves = {m: ([getattr(p, f"rpcd_{agg}") for p in pts], [getattr(p, f"rpca_{agg}") for p in pts])
              for m, pts in result.curves.items()}
    markers = {m: {_short_count(b): (p["rpcd"], p["rpca"]) for b, p in result.budget_points[m].items()}
               for m in result.methods}
    paths = [figures.curve_figure(curves, fig_dir / "rpcd_rpca_curve.png", markers=markers,
                                  title=f"RPCD–RPCA over the score sweep ({agg} over {len(result.frames)} frames)")]
    mid = result.budgets[len(result.budgets) // 2 - 1] if len(result.budgets) > 1 else result.budgets[0]
    paths.append(figures.range_band_figure({m: result.range_bands[m][mid] for m in result.methods},
                                           fig_dir / "range_bands.png", title=f"RPCD / RPCA per range band at ∼{mid} points/frame"))
    if figure_frames > 0:
        ours = _pick_method(methods, "denserradar", "ours", "model") or result.methods[0]
        cfar = _pick_method([m for m in methods if m != ours], "cacfar", "cfar")
        shown = [ours] + ([cfar] if cfar else [m for m in result.methods if m != ours][:1])
        # the frames with the most GT points read best
        n_gt = {(r["sequence"], r["frame"]): r["n_gt"] for r in result.per_frame}
        by_size = sorted(result.frames, key=lambda k: -n_gt[(k.sequence, k.stem)])
        for key in by_size[:figure_frames]:
            panels = {"Dense GT": gt.load_points(key, source=result.config.gt_points)}
            for m in shown:
                loaded = methods[m].load(key)
                xyz, sc = loaded if loaded is not None else (np.zeros((0, 3)), np.zeros(0))
                panels[f"{m} (∼{mid})"] = xyz[sc > budget_thr[m][mid]]
            paths.append(figures.bev_figure(panels, fig_dir / f"bev_{key.sequence}_{key.stem}.png",
                                            suptitle=f"{key}"))
    return paths
