"""k-d trees of point clouds (scipy's cKDTree), built the fast way.

scipy balances a cKDTree by median splits and compacts its nodes by default; on LiDAR-size clouds both
cost more than they save: a 120k-point tree builds in 20 ms instead of 40 ms, and 5k nearest-neighbour
queries take the same time (3.8 vs 4.1 ms; benchmarks/gt.md). Queries are exact either way; only the
order of a point's k neighbours can differ, so sums over them change by rounding (loam-icp poses
identical, map-icp's within 1.4e-7 over 20 scans). The GT pipeline rebuilds trees per scan (map-icp's local map, normals, weather filter,
quality signals), which is where this counts.
"""

from __future__ import annotations

import numpy as np


def kd_tree(points: np.ndarray, leafsize: int = 16):
    """``scipy.spatial.cKDTree`` of ``(N, 3)`` points (any ``(N, d)``), unbalanced and uncompacted."""
    from scipy.spatial import cKDTree

    return cKDTree(np.asarray(points, dtype=np.float64), leafsize=leafsize, balanced_tree=False,
                   compact_nodes=False)


__all__ = ["kd_tree"]
