"""The per-frame kernel of the evaluation: the counts of one frame at every threshold of a score sweep
(RPCD/RPCA numerators and denominators, per range band, F-score, occupancy IoU, Chamfer at the budgets).
Pure arrays in, arrays out; the protocol (:mod:`denserradar.metrics.evaluate`) aggregates them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from denserradar.metrics.neighbours import GTIndex, match_scores
from denserradar.metrics.occupancy import CartesianGrid
from denserradar.metrics.pointcloud import as_points, band_index, build_tree, f_score_from, nearest_distance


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
