"""Point-cloud metrics: RPCD, RPCA, Chamfer distance, F-score and per-range-band scores.

Definitions (the paper, Sec. IV-B; the official code's ``metric``):

* **RPCD** (density) = share of ground-truth points with a predicted point within ``δd`` (0.3 m).
* **RPCA** (accuracy) = share of predicted points with a ground-truth point within ``δa`` (0.5 m).

Conventions (one for the whole package):

* "Within δ" is **inclusive**: a neighbour at exactly ``δ`` counts (``d <= δ``), as scipy's
  ``query_ball_point`` used by the official code.
* **Empty sets.** A ratio whose denominator is empty is *undefined* and returned as ``nan``:
  RPCD of an empty ground truth, RPCA of an empty prediction (and Chamfer / F-score when either set
  is empty). ``nan`` is the only sentinel; aggregation (:mod:`denserradar.metrics.evaluate`) excludes
  undefined frames from per-frame means and counts them, while pooled ratios sum numerators and
  denominators over frames. A non-empty set against an empty one scores 0 (nothing is matched).

All points are ``(N, 3)`` x, y, z in metres (radar frame). The neighbour search behind RPCD/RPCA
lives in :mod:`denserradar.metrics.neighbours` (a numba hash grid, or scipy ``cKDTree`` queries with
``distance_upper_bound``; identical answers); Chamfer distances use ``cKDTree``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from denserradar.metrics.neighbours import GTIndex, match_scores, query_order

# Range bands of the per-band report (m): [lo, hi).
DEFAULT_RANGE_BANDS_M: tuple[tuple[float, float], ...] = ((0.0, 20.0), (20.0, 40.0), (40.0, 80.0),
                                                          (80.0, float("inf")))


def as_points(xyz, name: str = "points") -> np.ndarray:
    """Validate and return ``(N, 3)`` float64 points (finite)."""
    arr = np.asarray(xyz, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _check_delta(delta_m: float, name: str) -> float:
    delta_m = float(delta_m)
    if not np.isfinite(delta_m) or delta_m <= 0:
        raise ValueError(f"{name} must be a finite distance > 0 m, got {delta_m}")
    return delta_m


def build_tree(xyz: np.ndarray):
    """A ``cKDTree`` of ``(N, 3)`` points (``None`` for an empty set), built as :class:`GTIndex` does."""
    return GTIndex(as_points(xyz)).tree


def nearest_distance(query_xyz: np.ndarray, tree, *, max_distance_m: float = np.inf,
                     workers: int = -1, seed: int = 0) -> np.ndarray:
    """``(N,)`` distance (m) from each query point to its nearest point in ``tree``.

    Distances greater than ``max_distance_m`` come back as ``inf`` (a neighbour at exactly
    ``max_distance_m`` is kept: inclusive bound). ``tree=None`` (empty set) gives all ``inf``.
    Queries run in :func:`query_order` (local, in shuffled blocks).
    """
    query_xyz = as_points(query_xyz, "query_xyz")
    n = len(query_xyz)
    if tree is None or n == 0:
        return np.full(n, np.inf)
    # cKDTree's bound is strict (d < bound); the next float up makes it inclusive.
    bound = np.inf if not np.isfinite(max_distance_m) else float(np.nextafter(max_distance_m, np.inf))
    order = query_order(query_xyz, seed=seed)
    dist_shuffled, _ = tree.query(query_xyz[order], k=1, distance_upper_bound=bound, workers=workers)
    dist = np.empty(n)
    dist[order] = dist_shuffled
    dist[dist > max_distance_m] = np.inf
    return dist


def has_neighbour(query_xyz: np.ndarray, tree, radius_m: float, *, workers: int = -1) -> np.ndarray:
    """``(N,)`` bool: the query point has a point of ``tree`` within ``radius_m`` (inclusive)."""
    radius_m = _check_delta(radius_m, "radius_m")
    return np.isfinite(nearest_distance(query_xyz, tree, max_distance_m=radius_m, workers=workers))


def max_score_within(gt_xyz: np.ndarray, pred_xyz: np.ndarray, pred_score: np.ndarray, radius_m: float, *,
                     index: GTIndex | None = None, engine: str = "auto", workers: int = -1) -> np.ndarray:
    """``(M,)`` for each GT point, the largest score of the predicted points within ``radius_m``
    (inclusive), ``-inf`` where there is none.

    GT point ``g`` is covered at threshold ``s`` (keeping ``score > s``) iff ``result[g] > s``, so a
    single search answers RPCD for every threshold (:func:`denserradar.metrics.neighbours.match_scores`).

    Args:
        gt_xyz: ``(M, 3)`` GT points (m); index: optional prebuilt :class:`GTIndex` of them.
        pred_xyz: ``(N, 3)`` predicted points (m); pred_score: ``(N,)`` finite scores.
        engine: ``"auto"`` (numba hash grid if available), ``"grid"`` or ``"kdtree"``.
    """
    radius_m = _check_delta(radius_m, "radius_m")
    pred_xyz = as_points(pred_xyz, "pred_xyz")
    pred_score = _check_scores(pred_score, len(pred_xyz))
    index = index if index is not None else GTIndex(as_points(gt_xyz, "gt_xyz"))
    best, _ = match_scores(index, pred_xyz, pred_score, delta_density_m=radius_m, delta_accuracy_m=radius_m,
                           engine=engine, workers=workers)
    return best


def _check_scores(score, n: int) -> np.ndarray:
    score = np.asarray(score, dtype=np.float64).ravel()
    if score.shape != (n,):
        raise ValueError(f"pred_score must have shape ({n},), got {score.shape}")
    if not np.all(np.isfinite(score)):
        raise ValueError("pred_score contains NaN or inf")
    return score


def _ratio(num: int | float, den: int | float) -> float:
    return float(num) / float(den) if den > 0 else float("nan")


@dataclass(frozen=True)
class PointMatch:
    """Per-point match flags of one prediction against one ground truth.

    Attributes:
        gt_covered: ``(M,)`` bool, a predicted point within ``delta_density_m`` of the GT point.
        pred_accurate: ``(N,)`` bool, a GT point within ``delta_accuracy_m`` of the predicted point.
    """

    gt_covered: np.ndarray
    pred_accurate: np.ndarray

    @property
    def rpcd(self) -> float:
        return _ratio(np.count_nonzero(self.gt_covered), self.gt_covered.size)

    @property
    def rpca(self) -> float:
        return _ratio(np.count_nonzero(self.pred_accurate), self.pred_accurate.size)


def match_points(pred_xyz: np.ndarray, gt_xyz: np.ndarray, *, delta_density_m: float = 0.3,
                 delta_accuracy_m: float = 0.5, index: GTIndex | None = None, engine: str = "auto",
                 workers: int = -1) -> PointMatch:
    """Match flags behind RPCD / RPCA (see :class:`PointMatch`).

    Args:
        pred_xyz: ``(N, 3)`` predicted points (m).
        gt_xyz: ``(M, 3)`` ground-truth points (m).
        delta_density_m: δd of RPCD (m, inclusive).
        delta_accuracy_m: δa of RPCA (m, inclusive).
        index: optional prebuilt :class:`GTIndex` of ``gt_xyz`` (reuse it across methods and thresholds).
        engine: neighbour search, ``"auto"``, ``"grid"`` (numba) or ``"kdtree"`` (same answers).
    """
    pred_xyz = as_points(pred_xyz, "pred_xyz")
    delta_density_m = _check_delta(delta_density_m, "delta_density_m")
    delta_accuracy_m = _check_delta(delta_accuracy_m, "delta_accuracy_m")
    index = index if index is not None else GTIndex(as_points(gt_xyz, "gt_xyz"))
    best, accurate = match_scores(index, pred_xyz, np.zeros(len(pred_xyz)), delta_density_m=delta_density_m,
                                  delta_accuracy_m=delta_accuracy_m, engine=engine, workers=workers)
    return PointMatch(gt_covered=best > -np.inf, pred_accurate=accurate)


def rpcd_rpca(pred_xyz: np.ndarray, gt_xyz: np.ndarray, *, delta_density_m: float = 0.3,
              delta_accuracy_m: float = 0.5, engine: str = "auto") -> tuple[float, float]:
    """``(RPCD, RPCA)`` of one frame.

    ``RPCD = |{g ∈ GT : ∃p ∈ P, ‖p − g‖ ≤ δd}| / |GT|``,
    ``RPCA = |{p ∈ P : ∃g ∈ GT, ‖p − g‖ ≤ δa}| / |P|``.

    Args:
        pred_xyz: ``(N, 3)`` predicted points, radar frame (m).
        gt_xyz: ``(M, 3)`` ground-truth points, same frame (m).
        delta_density_m, delta_accuracy_m: the radii δd, δa (m, inclusive).
        engine: neighbour search (:mod:`denserradar.metrics.neighbours`; all give the same answer).

    Returns:
        ``(rpcd, rpca)`` in [0, 1]; ``nan`` where the denominator set is empty (module docstring).
    """
    m = match_points(pred_xyz, gt_xyz, delta_density_m=delta_density_m, delta_accuracy_m=delta_accuracy_m,
                     engine=engine)
    return m.rpcd, m.rpca


def chamfer_distance(pred_xyz: np.ndarray, gt_xyz: np.ndarray, *, workers: int = -1) -> float:
    """Symmetric Chamfer distance (m): ``mean_p min_g ‖p − g‖ + mean_g min_p ‖g − p‖``.

    Plain (not squared) Euclidean distances, so the unit is metres; ``nan`` if either set is empty.
    """
    pred_xyz = as_points(pred_xyz, "pred_xyz")
    gt_xyz = as_points(gt_xyz, "gt_xyz")
    if len(pred_xyz) == 0 or len(gt_xyz) == 0:
        return float("nan")
    d_pg = nearest_distance(pred_xyz, build_tree(gt_xyz), workers=workers)
    d_gp = nearest_distance(gt_xyz, build_tree(pred_xyz), workers=workers)
    return float(d_pg.mean() + d_gp.mean())


def f_score(pred_xyz: np.ndarray, gt_xyz: np.ndarray, *, threshold_m: float = 0.5,
            workers: int = -1) -> float:
    """F-score at ``threshold_m``: harmonic mean of precision (share of predicted points with a GT
    point within the threshold) and recall (share of GT points with a predicted point within it).

    ``nan`` if either set is empty; 0 when precision and recall are both 0.
    """
    pred_xyz = as_points(pred_xyz, "pred_xyz")
    gt_xyz = as_points(gt_xyz, "gt_xyz")
    threshold_m = _check_delta(threshold_m, "threshold_m")
    if len(pred_xyz) == 0 or len(gt_xyz) == 0:
        return float("nan")
    precision = has_neighbour(pred_xyz, build_tree(gt_xyz), threshold_m, workers=workers).mean()
    recall = has_neighbour(gt_xyz, build_tree(pred_xyz), threshold_m, workers=workers).mean()
    return f_score_from(precision, recall)


def f_score_from(precision: float, recall: float) -> float:
    """``2PR / (P + R)`` (0 when both are 0, ``nan`` if either is ``nan``)."""
    if np.isnan(precision) or np.isnan(recall):
        return float("nan")
    return 0.0 if precision + recall == 0 else float(2 * precision * recall / (precision + recall))


def validate_bands(bands: Sequence[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """Check range bands ``[(lo_m, hi_m), ...]``: ``0 <= lo < hi``, sorted, non-overlapping."""
    out = tuple((float(lo), float(hi)) for lo, hi in bands)
    if not out:
        raise ValueError("at least one range band is needed")
    for i, (lo, hi) in enumerate(out):
        if not (0 <= lo < hi):
            raise ValueError(f"range band {i} must satisfy 0 <= lo < hi, got ({lo}, {hi})")
        if i and lo < out[i - 1][1]:
            raise ValueError(f"range bands must be sorted and must not overlap: {out}")
    return out


def band_label(band: tuple[float, float]) -> str:
    lo, hi = band
    return f"{lo:g}+ m" if not np.isfinite(hi) else f"{lo:g}-{hi:g} m"


def band_index(xyz: np.ndarray, bands: Sequence[tuple[float, float]]) -> np.ndarray:
    """``(N,)`` int: index of the range band ``[lo, hi)`` holding each point's range, −1 if none."""
    bands = validate_bands(bands)
    rng = np.linalg.norm(as_points(xyz), axis=1)
    out = np.full(len(rng), -1, dtype=np.int64)
    for i, (lo, hi) in enumerate(bands):
        out[(rng >= lo) & (rng < hi)] = i
    return out


def range_band_scores(pred_xyz: np.ndarray, gt_xyz: np.ndarray, *,
                      bands: Sequence[tuple[float, float]] = DEFAULT_RANGE_BANDS_M,
                      delta_density_m: float = 0.3, delta_accuracy_m: float = 0.5) -> list[dict]:
    """RPCD / RPCA per range band.

    A GT point belongs to the band of its own range, a predicted point to the band of its range;
    neighbours are searched across all bands (a GT point at 19.9 m is covered by a prediction at
    20.1 m). Returns one dict per band: ``band``, ``n_gt``, ``n_gt_covered``, ``n_pred``,
    ``n_pred_accurate``, ``rpcd``, ``rpca`` (``nan`` for an empty denominator).
    """
    m = match_points(pred_xyz, gt_xyz, delta_density_m=delta_density_m, delta_accuracy_m=delta_accuracy_m)
    bands = validate_bands(bands)
    gb, pb = band_index(gt_xyz, bands), band_index(pred_xyz, bands)
    rows = []
    for i, band in enumerate(bands):
        n_gt, n_cov = int(np.count_nonzero(gb == i)), int(np.count_nonzero(m.gt_covered[gb == i]))
        n_pred, n_acc = int(np.count_nonzero(pb == i)), int(np.count_nonzero(m.pred_accurate[pb == i]))
        rows.append({"band": band_label(band), "n_gt": n_gt, "n_gt_covered": n_cov, "n_pred": n_pred,
                     "n_pred_accurate": n_acc, "rpcd": _ratio(n_cov, n_gt), "rpca": _ratio(n_acc, n_pred)})
    return rows


def coverage_levels(gt_xyz: np.ndarray, pred_xyz: np.ndarray, pred_score: np.ndarray,
                    thresholds: Sequence[float], *, delta_density_m: float = 0.3, index: GTIndex | None = None,
                    engine: str = "auto", workers: int = -1) -> np.ndarray:
    """For a sweep of score thresholds, how many of them leave each GT point covered.

    With thresholds sorted ascending ``s_0 < s_1 < …``, keeping predictions with ``score > s_t``
    gives nested sets, so a GT point covered at ``s_t`` is covered at every lower threshold. The
    result ``levels`` (``(M,)`` int) encodes all of them at once: GT point ``g`` is covered at
    threshold ``s_t`` iff ``levels[g] > t``. One search (:func:`max_score_within`) gives each GT
    point the best score within ``δd``; the levels are where that score falls among the thresholds.

    Args:
        gt_xyz: ``(M, 3)`` ground truth (m); index: optional prebuilt :class:`GTIndex` of it.
        pred_xyz: ``(N, 3)`` candidate points (m); ``pred_score``: ``(N,)`` their scores.
        thresholds: strictly increasing score thresholds (``-inf`` allowed: keep everything).
    """
    thr = np.asarray(thresholds, dtype=np.float64).ravel()
    if thr.size and np.any(np.diff(thr) <= 0):
        raise ValueError(f"thresholds must be strictly increasing, got {thr}")
    best = max_score_within(gt_xyz, pred_xyz, pred_score, delta_density_m, index=index, engine=engine,
                            workers=workers)
    # covered at s_t iff best > s_t  ⇒  levels = #{t : s_t < best}
    return np.searchsorted(thr, best, side="left").astype(np.int32)
