"""Fixed point budgets: the paper compares methods at about the same mean number of points per frame.

Budgets are given for the K-Radar grid (5k / 10k / 20k / 50k points per frame) and scale with the
number of spatial cells of the radar grid, so a small simulated radar gets proportionally smaller
budgets: ``budget_grid = round(budget_kradar · grid.num_cells / kradar.num_cells)``.

A point budget is a count of grid cells, shared by CFAR (candidate calibration), training (validation)
and the metrics (the evaluation protocol), so it lives here, below all of them. The budgets of a run
are its config's ``eval.budgets`` / ``eval.scale_budgets``; :func:`budget_points` turns them into
points per frame on a grid, and every part that needs "the largest budget" asks :func:`largest_budget`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from denserradar.geometry.grid import RadarGrid

PAPER_BUDGETS = (5000, 10000, 20000, 50000)


def scale_budgets(budgets: Sequence[int], grid: RadarGrid) -> list[int]:
    """K-Radar point budgets scaled to ``grid`` (the native radar grid) by its number of cells."""
    factor = grid.num_cells / RadarGrid.kradar().num_cells
    return [max(1, int(round(b * factor))) for b in budgets]


def budget_points(budgets: Sequence[int], grid: RadarGrid, *, scale: bool = True) -> list[int]:
    """Points per frame on ``grid`` of the budgets of a run (``scale``: ``eval.scale_budgets``)."""
    return scale_budgets(budgets, grid) if scale else [int(b) for b in budgets]


def largest_budget(budgets: Sequence[int], grid: RadarGrid, *, scale: bool = True) -> int:
    """The largest of :func:`budget_points` (what candidates must reach so that every budget can be met)."""
    return max(budget_points(budgets, grid, scale=scale))


def threshold_for_budget(scores: Sequence[np.ndarray], target_mean_points: float) -> float:
    """The score threshold ``s`` such that keeping points with ``score > s`` gives, over the frames,
    a mean number of points per frame as close as possible to ``target_mean_points``.

    Args:
        scores: one ``(N_k,)`` array of candidate scores per frame.
        target_mean_points: wanted mean points per frame.

    Returns:
        The threshold (``-inf`` when the candidates do not reach the budget: keep everything).
        Exact: the pooled scores are sorted once, so ties are the only source of deviation.
    """
    if target_mean_points <= 0:
        raise ValueError(f"target_mean_points must be > 0, got {target_mean_points}")
    n_frames = len(scores)
    if n_frames == 0:
        raise ValueError("no frames to solve a point budget on")
    pooled = np.concatenate([np.asarray(s, dtype=np.float64).ravel() for s in scores])
    total = int(round(target_mean_points * n_frames))
    if total >= pooled.size:
        return -np.inf
    # keep the `total` largest: threshold just below the total-th largest score
    kth = np.partition(pooled, pooled.size - total)[pooled.size - total:]
    lowest_kept = kth.min()
    below = pooled[pooled < lowest_kept]
    return float(below.max()) if below.size else -np.inf


def mean_points_above(scores: Sequence[np.ndarray], threshold: float) -> float:
    """Mean over frames of the number of scores strictly above ``threshold``."""
    return float(np.mean([np.count_nonzero(np.asarray(s) > threshold) for s in scores]))
