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

Fog defeats DROR. A fog bank is a soft target: every ray returns from the same short range, where the
backscatter of the droplets peaks behind the LiDAR's overlap region (Bijelic et al. 2018, "A benchmark for lidar
sensors in fog": returns at a few metres, weak), so the returns form a dense shell around the sensor and every
one of them has neighbours. Measured on the all-weather training world (``benchmarks/allweather.md``): DROR removed
11 % of the fog returns, and the ±10 stitched frames of a car at 7-12 m/s smeared the shell into a tube of
~4,500 phantom GT voxels per frame in front of the radar (68 % of those sequences' GT). So in fog
(:data:`FOG_WORDS`, ``fog_filter: auto``) a return is also removed when it is near (range below
``fog_max_range_m``) and dark (calibrated reflectivity, range-compensated, at most ``fog_max_reflectivity``:
Ouster's 1-100 scale is the Lambertian albedo in per cent, so 10 is darker than dry asphalt), as the
low-intensity stage of LIOR (Park, Kim & Kim 2020) does for snow: :func:`fog_outliers`. Not outside fog: wet and
snow-covered ground is that dark at that range (measured: 40-100 % of the near returns in the rain, sleet and
snow sequences of the same world), and DROR handles those particles (95-99 % recall).
"""

from __future__ import annotations

import numpy as np

from denserradar.geometry.kdtree import kd_tree

WEATHER_WORDS = ("rain", "snow", "sleet", "fog", "drizzle", "mist")
FOG_WORDS = ("fog", "mist")


def weather_wants_filter(weather: str) -> bool:
    """True when a ``description.txt`` weather value names precipitation or fog (e.g. ``heavysnow``, ``rain``)."""
    w = str(weather).lower()
    return any(word in w for word in WEATHER_WORDS)


def weather_is_fog(weather: str) -> bool:
    """True when a ``description.txt`` weather value names fog or mist (the dark near-return filter's condition)."""
    w = str(weather).lower()
    return any(word in w for word in FOG_WORDS)


def fog_outliers(xyz: np.ndarray, reflectivity: np.ndarray, *, max_range_m: float = 5.0,
                 max_reflectivity: float = 10.0) -> np.ndarray:
    """``(N,)`` bool: returns of one scan nearer than ``max_range_m`` (3D range, m) whose calibrated reflectivity
    (range-compensated; Ouster: 1-100 = Lambertian albedo in %) is at most ``max_reflectivity`` — a fog shell's
    returns (see the module docstring). No-return rows (at the origin) are never outliers.

    Args:
        xyz: ``(N, 3)`` LiDAR frame (m). reflectivity: ``(N,)`` the scan's ``reflectivity`` field.
    """
    if max_range_m <= 0 or max_reflectivity < 0:
        raise ValueError("fog_outliers needs max_range_m > 0 and max_reflectivity >= 0")
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    refl = np.asarray(reflectivity, dtype=np.float64).reshape(-1)
    if refl.shape[0] != xyz.shape[0]:
        raise ValueError(f"fog_outliers: {refl.shape[0]} reflectivity values for {xyz.shape[0]} points")
    r = np.linalg.norm(xyz, axis=1)
    return (r > 0) & (r < max_range_m) & (refl <= max_reflectivity)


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
    tree = kd_tree(xyz[reach])
    k = min(min_neighbours + 1, reach.size)  # + the point itself
    dist, _ = tree.query(xyz[near], k=k, distance_upper_bound=float(radius.max()), workers=threads)
    dist = dist.reshape(near.size, k)
    kth = dist[:, -1] if k == min_neighbours + 1 else np.full(near.size, np.inf)
    out[near] = ~(kth <= radius)
    return out


def dror_outliers_organised(xyz: np.ndarray, ring: np.ndarray, *, azimuth_resolution_deg: float,
                            column_step_deg: float, beta: float = 3.0, min_neighbours: int = 3,
                            min_radius_m: float = 0.04, max_range_m: float = 30.0,
                            chunk: int = 16384) -> np.ndarray:
    """:func:`dror_outliers` on the scan's range image instead of a k-d tree: the same outliers, faster.

    ``xyz``: ``(N, 3)`` returns of one spinning-LiDAR scan (LiDAR frame, m; no-return rows left out),
    ``ring``: ``(N,)`` their beam; ``column_step_deg``: the horizontal step between columns.

    Every return goes into a cell (ring, azimuth column); returns sharing a cell go into further layers. A
    point ``q`` within ``SR(p)`` of ``p`` is seen from the sensor at most ``θ = asin(SR(p) / r_xy(p))``
    away from ``p`` in azimuth and in elevation, and ``SR / r_xy = β α`` beyond ``SR_min / (β α)``: so the
    neighbours can only be in a fixed window of rings and columns around ``p`` (the rings whose elevations
    come within ``θ``, the columns within ``θ`` plus one). The 3 × 5 cells (rings ±1, columns ±2) are counted for every point with
    whole-image arithmetic; only points still short of ``min_neighbours`` search the rest of the window. Points closer than ``SR_min / (β α)`` horizontally (their ``θ``
    is larger) are counted with a k-d tree over the returns near the sensor. The count is exact, so the
    outliers equal :func:`dror_outliers`' (``tests/test_gt_weather.py`` checks it)."""
    if azimuth_resolution_deg <= 0 or column_step_deg <= 0 or beta <= 0 or min_neighbours < 1 \
            or min_radius_m < 0 or max_range_m <= 0:
        raise ValueError("DROR needs azimuth_resolution_deg > 0, column_step_deg > 0, beta > 0, "
                         "min_neighbours >= 1, min_radius_m >= 0, max_range_m > 0")
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    ring = np.asarray(ring).reshape(-1)
    if ring.shape[0] != xyz.shape[0]:
        raise ValueError(f"DROR: {ring.shape[0]} ring values for {xyz.shape[0]} points")
    n = xyz.shape[0]
    out = np.zeros(n, dtype=bool)
    r_xy = np.hypot(xyz[:, 0], xyz[:, 1])
    tested = r_xy <= max_range_m
    if not tested.any():
        return out
    ba = beta * np.deg2rad(azimuth_resolution_deg)
    radius = np.maximum(min_radius_m, ba * r_xy)
    theta = float(np.arcsin(min(ba, 1.0)))  # window half-angle for points with SR = β α r_xy
    wide = tested & (radius > ba * r_xy * (1 + 1e-12))  # SR_min dominates: a wider angle, k-d tree below
    # --- cells: ring (ordered by elevation) × azimuth column, layers for shared cells
    columns = max(1, int(round(360.0 / column_step_deg)))
    col_rad = 2 * np.pi / columns
    az = np.mod(np.arctan2(xyz[:, 1], xyz[:, 0]), 2 * np.pi)
    col = np.floor(az / col_rad + 0.5).astype(np.int64) % columns  # cells centred on the column azimuths
    el = np.arctan2(xyz[:, 2], r_xy)
    ids, ring_idx = np.unique(ring.astype(np.int64), return_inverse=True)
    lo = np.full(ids.size, np.inf)
    hi = np.full(ids.size, -np.inf)
    np.minimum.at(lo, ring_idx, el)
    np.maximum.at(hi, ring_idx, el)
    order = np.argsort((lo + hi) / 2, kind="stable")  # rings by elevation
    rank_of = np.empty_like(order)
    rank_of[order] = np.arange(order.size)
    ring_idx = rank_of[ring_idx]
    lo, hi = lo[order], hi[order]
    rings = ids.size
    # ring window: the farthest ring whose elevations come within θ of another ring's
    dr = 0
    for i in range(rings):
        near = np.flatnonzero((lo <= hi[i] + theta) & (hi >= lo[i] - theta))
        dr = max(dr, int(np.abs(near - i).max()))
    dc = int(np.ceil(theta / col_rad)) + 1
    if 2 * dc + 1 > columns:  # the window would wrap onto itself (a very coarse scan): the k-d tree
        return dror_outliers(xyz, azimuth_resolution_deg=azimuth_resolution_deg, beta=beta,
                             min_neighbours=min_neighbours, min_radius_m=min_radius_m, max_range_m=max_range_m)
    cell = ring_idx * columns + col
    srt = np.argsort(cell, kind="stable")
    _, first, inv = np.unique(cell[srt], return_index=True, return_inverse=True)
    layer = np.empty(n, dtype=np.int64)
    layer[srt] = np.arange(n) - first[inv]
    layers = int(layer.max()) + 1
    pr = max(dr, 1)  # rows of padding: at least the 3 × 5 cells of stage 1
    image = np.full((layers, rings + 2 * pr, columns + 2 * dc), -1, dtype=np.int64)
    image[layer, ring_idx + pr, col + dc] = np.arange(n)
    image[:, :, :dc] = image[:, :, columns:columns + dc]  # azimuth wraps around
    image[:, :, columns + dc:] = image[:, :, dc:2 * dc]
    r2 = radius * radius
    count = np.zeros(n, dtype=np.int64)
    # stage 1, whole-image arithmetic: first-layer returns against the first-layer returns of the 3 × 5 cells
    # around them (same ring ±2 columns: a ground return far away has only its own ring within reach)
    top = image[0]
    filled = top >= 0
    safe = np.where(filled, top, 0)
    coords = [np.where(filled, xyz[safe, i], np.nan) for i in range(3)]
    core = (slice(pr, pr + rings), slice(dc, dc + columns))
    r2_core = np.where(filled, r2[safe], -1.0)[core]
    cnt = np.zeros((rings, columns), dtype=np.int64)
    around = [(a, b) for a in (-1, 0, 1) for b in range(-2, 3) if (a, b) != (0, 0)]
    for a, b in around:
        shifted = (slice(pr + a, pr + a + rings), slice(dc + b, dc + b + columns))
        d2 = sum((c[core] - c[shifted]) ** 2 for c in coords)
        cnt += d2 <= r2_core  # NaN (no return) compares False
    first = layer == 0
    count[first] = cnt[ring_idx[first], col[first]]
    # stage 2, per point, for those still short of neighbours (and every return of a further layer): the rest
    # of the window in the first layer, the whole window in the further layers, and for further-layer returns
    # the first layer's 3 × 5 cells too
    oy, ox = np.meshgrid(np.arange(-dr, dr + 1), np.arange(-dc, dc + 1), indexing="ij")
    oy, ox = oy.ravel(), ox.ravel()
    in9 = (np.abs(oy) <= 1) & (np.abs(ox) <= 2)
    ry, rx = oy[~in9], ox[~in9]
    ny, nx = np.repeat([-1, 0, 1], 5), np.tile(np.arange(-2, 3), 3)
    todo = np.flatnonzero(tested & ~wide & ((count < min_neighbours) | ~first))
    # Candidates are first screened by range alone: a neighbour q within SR of p has |‖q‖ − ‖p‖| ≤ ‖q − p‖ ≤ SR
    # (triangle inequality), so the screen drops no neighbour, and one gather of the range image rejects most
    # window cells (a snow particle has few surfaces at its own range); the 3-D distance is computed only for
    # the cells that pass.
    r3 = np.sqrt(np.einsum("ni,ni->n", xyz, xyz))
    range_image = np.where(image >= 0, r3[np.maximum(image, 0)], np.nan)
    still = []
    for start in range(0, todo.size, chunk):
        p = todo[start:start + chunk]
        r0, c0 = ring_idx[p, None] + pr, col[p, None] + dc
        # (layer, rows, columns, only for further-layer p: a first-layer p counted these cells in stage 1)
        cells = [(0, r0 + ry[None, :], c0 + rx[None, :], False)]
        if layers > 1:
            cells += [(layer_i, r0 + oy[None, :], c0 + ox[None, :], False) for layer_i in range(1, layers)]
            cells.append((0, r0 + ny[None, :], c0 + nx[None, :], True))
        for layer_i, rows, cols, further_only in cells:
            rows, cols = np.broadcast_arrays(rows, cols)
            near_range = np.abs(range_image[layer_i][rows, cols] - r3[p, None]) <= radius[p, None]  # NaN: False
            if further_only:
                near_range &= ~first[p, None]
            pi, ki = np.nonzero(near_range)
            q = image[layer_i][rows[pi, ki], cols[pi, ki]]
            own = q != p[pi]
            pi, q = pi[own], q[own]
            diff = xyz[q] - xyz[p[pi]]
            close = np.einsum("ki,ki->k", diff, diff) <= r2[p[pi]]
            count[p] += np.bincount(pi[close], minlength=p.size)
        still.append(p[count[p] < min_neighbours])
    todo = np.concatenate(still) if still else todo[:0]
    out[todo] = True
    if wide.any():  # near the sensor: a k-d tree over the returns that can be their neighbours
        w = np.flatnonzero(wide)
        reach = np.flatnonzero(r_xy <= float(r_xy[w].max() + radius[w].max()))
        k = min(min_neighbours + 1, reach.size)
        dist, _ = kd_tree(xyz[reach]).query(xyz[w], k=k, distance_upper_bound=float(radius[w].max()))
        dist = dist.reshape(w.size, k)
        kth = dist[:, -1] if k == min_neighbours + 1 else np.full(w.size, np.inf)
        out[w] = ~(kth <= radius[w])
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
