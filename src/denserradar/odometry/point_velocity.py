"""Per-point radial-velocity error against the GT (issue 25): how right is each point's ``doppler`` column?

Each predicted point is matched to the nearest GT voxel *that has a velocity* (``GT_DIR``'s
``radial_velocity_mps``, finite rows only) within ``radius_m`` (inclusive, as the RPCD radius of the
evaluation, ``eval.delta_density_m`` = 0.3 m); its error is the *wrapped* difference

    e = wrap(doppler − v_gt) ∈ [−v_max, v_max),   wrap(x) = mod(x + v_max, 2 v_max) − v_max,

since a measured (or a head's) Doppler is only known modulo the span ``2 v_max`` while the GT is unaliased.
Points with no such voxel within the radius are unmatched (NaN) and counted, never scored.
Scored per method by ``denserradar odometry --gt GT_DIR`` on the points the odometry used.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from denserradar.geometry.grid import wrap_to_span


def wrapped_difference(a_mps, b_mps, span_mps: float) -> np.ndarray:
    """``wrap(a − b)`` into ``[−span/2, span/2)`` (m/s); NaN stays NaN."""
    return wrap_to_span(np.asarray(a_mps, dtype=np.float64) - np.asarray(b_mps, dtype=np.float64), span_mps)


def point_velocity_errors(pred_xyz: np.ndarray, pred_doppler_mps: np.ndarray, gt_xyz: np.ndarray,
                          gt_velocity_mps: np.ndarray, *, radius_m: float, span_mps: float) -> np.ndarray:
    """``(N,)`` wrapped velocity error (m/s) of each predicted point against its nearest GT voxel with a
    velocity within ``radius_m`` (inclusive); NaN where there is none or the point's Doppler is NaN.

    Args:
        pred_xyz: ``(N, 3)`` points, radar frame (m); pred_doppler_mps ``(N,)`` their Doppler (m/s, aliased).
        gt_xyz: ``(M, 3)`` GT voxel centres (m); gt_velocity_mps ``(M,)`` (m/s, unaliased, NaN unknown).
        radius_m: match radius (m); span_mps: the unambiguous span ``2 v_max`` (m/s).
    """
    pred_xyz = np.asarray(pred_xyz, dtype=np.float64).reshape(-1, 3)
    dop = np.asarray(pred_doppler_mps, dtype=np.float64).ravel()
    gt_xyz = np.asarray(gt_xyz, dtype=np.float64).reshape(-1, 3)
    gt_v = np.asarray(gt_velocity_mps, dtype=np.float64).ravel()
    if len(dop) != len(pred_xyz):
        raise ValueError(f"{len(pred_xyz)} points but {len(dop)} Doppler values")
    if len(gt_v) != len(gt_xyz):
        raise ValueError(f"{len(gt_xyz)} GT voxels but {len(gt_v)} velocities")
    if not radius_m > 0:
        raise ValueError(f"radius_m must be > 0, got {radius_m}")
    out = np.full(len(pred_xyz), np.nan)
    known = np.isfinite(gt_v)
    if not known.any() or not len(pred_xyz):
        return out
    tree = cKDTree(gt_xyz[known])
    # a bound just above the radius, then the inclusive test: a voxel at exactly radius_m matches
    dist, idx = tree.query(pred_xyz, k=1, distance_upper_bound=np.nextafter(radius_m, np.inf))
    hit = np.isfinite(dist) & (dist <= radius_m)
    out[hit] = wrapped_difference(dop[hit], gt_v[known][idx[hit]], span_mps)
    return out


def velocity_error_stats(errors_mps: np.ndarray) -> dict:
    """``{"rmse_mps", "median_abs_mps", "matched", "points", "matched_share"}`` of :func:`point_velocity_errors`
    output (NaN = unmatched, left out of the RMSE and the median); NaN statistics when nothing matched."""
    e = np.asarray(errors_mps, dtype=np.float64).ravel()
    ok = np.isfinite(e)
    n = int(ok.sum())
    return {"rmse_mps": float(np.sqrt(np.mean(e[ok] ** 2))) if n else float("nan"),
            "median_abs_mps": float(np.median(np.abs(e[ok]))) if n else float("nan"),
            "matched": n, "points": int(len(e)), "matched_share": n / len(e) if len(e) else float("nan")}


def frame_point_velocity_errors(gt_store, key, xyz: np.ndarray, doppler_mps: np.ndarray, *,
                                radius_m: float) -> np.ndarray:
    """:func:`point_velocity_errors` of one frame's points against GT folder ``gt_store``
    (:class:`~denserradar.io.gt_store.GTStore`) frame ``key``; all NaN when the frame has no GT velocity
    or no GT frame."""
    if not gt_store.has(key):
        return np.full(len(xyz), np.nan)
    velocity = gt_store.load_radial_velocity(key)
    if velocity is None:
        return np.full(len(xyz), np.nan)
    gt_xyz = gt_store.load_points(key)  # voxel centres, row by row beside the velocities
    return point_velocity_errors(xyz, doppler_mps, gt_xyz, velocity, radius_m=radius_m,
                                 span_mps=gt_store.native_grid.doppler_span_mps)


__all__ = ["frame_point_velocity_errors", "point_velocity_errors", "velocity_error_stats", "wrapped_difference"]
