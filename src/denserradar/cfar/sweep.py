"""Fixed point budgets for CFAR: sweep and solve the threshold scale that gives a mean point count.

A CFAR score is ``power / threshold``; keeping ``score > s`` is the detector with its threshold
scaled by ``s``. For CA-CFAR that is the multiplier ``α' = s·α``, i.e. a false-alarm rate
``Pfa' = (1 + s·α/N)^(−N)`` (:func:`equivalent_ca_pfa`); for OS-CFAR a scaled order statistic. The
solver uses the project's :func:`denserradar.geometry.budget.threshold_for_budget` (exact over the
pooled scores), so one set of candidate scores serves every budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from denserradar.cfar.detectors import ca_alpha, ca_pfa
from denserradar.geometry.budget import mean_points_above, threshold_for_budget


@dataclass
class BudgetSetting:
    """The score threshold that yields a budget on a set of frames."""

    budget: float  # requested mean points per frame
    score_threshold: float  # keep score > this (the threshold scale s)
    mean_points: float  # achieved mean points per frame
    pfa: float | None = None  # equivalent CA-CFAR false-alarm rate (CA only)

    def to_dict(self) -> dict:
        d = asdict(self)
        if not np.isfinite(d["score_threshold"]):
            d["score_threshold"] = None  # JSON has no -inf: None = keep every candidate
        return d


def equivalent_ca_pfa(scale: float, *, pfa: float, n_train: int) -> float:
    """Pfa of CA-CFAR whose threshold is ``scale`` × the one designed for ``pfa`` (N training cells)."""
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale must be a finite number > 0, got {scale}")
    return ca_pfa(scale * ca_alpha(pfa, n_train), n_train)


def scale_for_ca_pfa(target_pfa: float, *, pfa: float, n_train: int) -> float:
    """The score threshold (scale) equivalent to designing CA-CFAR for ``target_pfa`` instead of ``pfa``."""
    return ca_alpha(target_pfa, n_train) / ca_alpha(pfa, n_train)


def solve_score_threshold(scores_per_frame: Sequence[np.ndarray], target_mean_points: float) -> BudgetSetting:
    """The score threshold giving ``target_mean_points`` mean points per frame (``-inf``: the candidates
    do not reach the budget, keep them all)."""
    s = threshold_for_budget(scores_per_frame, target_mean_points)
    return BudgetSetting(float(target_mean_points), float(s), mean_points_above(scores_per_frame, s))


def sweep_budgets(scores_per_frame: Sequence[np.ndarray], budgets: Sequence[float], *,
                  ca_design_pfa: float | None = None, n_train: int | None = None) -> list[BudgetSetting]:
    """One :class:`BudgetSetting` per budget; with ``ca_design_pfa`` and ``n_train`` (CA-CFAR) each
    also gets the equivalent design Pfa."""
    if len(budgets) == 0:
        raise ValueError("no budgets given")
    out = []
    for b in budgets:
        setting = solve_score_threshold(scores_per_frame, b)
        if ca_design_pfa is not None and n_train is not None and np.isfinite(setting.score_threshold) \
                and setting.score_threshold > 0:
            setting.pfa = equivalent_ca_pfa(setting.score_threshold, pfa=ca_design_pfa, n_train=n_train)
        out.append(setting)
    return out


def sweep_scales(scores_per_frame: Sequence[np.ndarray], scales: Sequence[float]) -> list[tuple[float, float]]:
    """``(scale, mean points per frame)`` for each threshold scale: the point-count curve."""
    return [(float(s), mean_points_above(scores_per_frame, s)) for s in scales]


def top_scores(scores: np.ndarray, keep: int) -> np.ndarray:
    """The ``keep`` largest scores (all if fewer): enough of a frame to solve any mean budget over
    ``F`` frames with ``keep = budget · F``."""
    scores = np.asarray(scores, dtype=np.float32).ravel()
    if keep >= scores.size:
        return scores
    return np.partition(scores, scores.size - keep)[scores.size - keep:]


__all__ = ["BudgetSetting", "equivalent_ca_pfa", "scale_for_ca_pfa", "solve_score_threshold", "sweep_budgets",
           "sweep_scales", "top_scores"]
