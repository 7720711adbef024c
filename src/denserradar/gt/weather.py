"""LiDAR weather-noise removal before stitching: DROR (Charron, Phillips & Waslander 2018).

Rain drops, snow flakes and fog droplets return isolated points near the sensor. A real surface returns
a dense patch whose point spacing grows with range (the beams diverge); a particle has no neighbours at
that spacing. DROR keeps a point when at least ``min_neighbours`` other points lie within

    SR(p) = max(SR_min, β · r_xy(p) · α)

(``r_xy`` horizontal range, ``α`` the angular resolution in radians, ``β`` a multiplier; Charron et al. use
β = 3, k_min = 3, SR_min = 0.04 m with the horizontal resolution of a VLP-16, whose rings are 2° apart).
Here ``α`` is the larger of the horizontal step and the ring spacing: with a 2048-column OS2 the rings
(0.35°) are twice as far apart as the columns (0.18°), and a radius from the columns alone leaves points of
surfaces seen at grazing angles without neighbours (benchmarks/gt.md). Points farther than ``max_range_m`` are kept
untested (particle returns are short-range; this bounds the cost).

The filter is on for the weather words of ``description.txt`` in :data:`WEATHER_WORDS` (``enabled: auto``),
or always / never (``on`` / ``off``). Its removals are scored against the simulator's particle truth
(``sim_truth/lidar_particles_LLLLL.npy``) in ``benchmarks/bench_gt_odometry.py`` and the tests.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

WEATHER_WORDS = ("rain", "snow", "sleet", "fog", "drizzle", "mist")


def weather_wants_filter(weather: str) -> bool:
    """True when a ``description.txt`` weather value names precipitation or fog (e.g. ``heavysnow``, ``rain``)."""
    w = str(weather).lower()
    return any(word in w for word in WEATHER_WORDS)


def dror_outliers(xyz: np.ndarray, *, azimuth_resolution_deg: float, beta: float = 3.0, min_neighbours: int = 3,
                  min_radius_m: float = 0.04, max_range_m: float = 30.0, threads: int = 1) -> np.ndarray:
    """``(N,)`` bool: DROR outliers (weather noise) among ``(N, 3)`` points of one scan (LiDAR frame, m)."""
    if azimuth_resolution_deg <= 0 or beta <= 0 or min_neighbours < 1 or min_radius_m < 0 or max_range_m <= 0:
        raise ValueError("DROR needs azimuth_resolution_deg > 0, beta > 0, min_neighbours >= 1, "
                         "min_radius_m >= 0, max_range_m > 0")
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(xyz.shape[0], dtype=bool)
    r_xy = np.hypot(xyz[:, 0], xyz[:, 1])
    near = np.flatnonzero(r_xy <= max_range_m)
    if near.size == 0:
        return out
    radius = np.maximum(min_radius_m, beta * r_xy[near] * np.deg2rad(azimuth_resolution_deg))
    # neighbours can lie beyond max_range_m: search among every point within reach of the tested ones
    reach = np.flatnonzero(r_xy <= max_range_m + float(radius.max()))
    tree = cKDTree(xyz[reach])
    k = min(min_neighbours + 1, reach.size)  # + the point itself
    dist, _ = tree.query(xyz[near], k=k, distance_upper_bound=float(radius.max()), workers=threads)
    dist = dist.reshape(near.size, k)
    kth = dist[:, -1] if k == min_neighbours + 1 else np.full(near.size, np.inf)
    out[near] = ~(kth <= radius)
    return out


def azimuth_resolution_from_rings(xyz: np.ndarray, ring: np.ndarray | None, default_deg: float) -> float:
    """Horizontal angular resolution (deg) of a spinning-LiDAR scan: the median azimuth step between
    consecutive returns of the same ring (no-return rows need not be present); ``default_deg`` without rings
    or with too few returns."""
    if ring is None or len(xyz) < 64:
        return default_deg
    xyz = np.asarray(xyz)
    az = np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))
    ring = np.asarray(ring).astype(np.int64)
    order = np.lexsort((az, ring))
    step = np.diff(az[order])
    same = ring[order][1:] == ring[order][:-1]
    step = step[same & (step > 1e-4)]
    return float(np.median(step)) if step.size >= 32 else default_deg


def elevation_resolution_from_rings(xyz: np.ndarray, ring: np.ndarray | None, default_deg: float) -> float:
    """Vertical angular step (deg) between neighbouring rings: the median difference of the rings' median
    elevations; ``default_deg`` without rings."""
    if ring is None or len(xyz) < 64:
        return default_deg
    xyz = np.asarray(xyz)
    el = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    ring = np.asarray(ring).astype(np.int64)
    ids = np.unique(ring)
    if ids.size < 2:
        return default_deg
    med = np.sort([np.median(el[ring == i]) for i in ids])
    return float(np.median(np.diff(med)))


def removal_scores(removed: np.ndarray, is_particle: np.ndarray) -> dict[str, float]:
    """Precision / recall of removed points against the particle truth (both ``(N,)`` bool); NaN if undefined."""
    removed = np.asarray(removed, dtype=bool)
    is_particle = np.asarray(is_particle, dtype=bool)
    tp = int((removed & is_particle).sum())
    return {"precision": tp / int(removed.sum()) if removed.any() else float("nan"),
            "recall": tp / int(is_particle.sum()) if is_particle.any() else float("nan"),
            "removed": int(removed.sum()), "particles": int(is_particle.sum())}
