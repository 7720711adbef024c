"""Vectorised analytic ray casting against ground, yaw-oriented boxes and vertical cylinders.

All rays share one origin (a sensor). For speed, rays are sorted by azimuth once; each primitive
is tested only against the rays inside the angular cone of its bounding sphere (a contiguous
azimuth slice of the sorted rays plus an elevation mask).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from denserradar.synth.scene import ASPHALT, Ground, Primitives

EPS_T = 1e-6


@dataclass
class Hits:
    """First intersection of each ray (world frame).

    Attributes:
        t: ``(N,)`` distance along the (unit) ray to the hit (m), ``inf`` where nothing is hit.
        normal: ``(N, 3)`` unit surface normal facing the sensor.
        material: ``(N,)`` material index (−1 where nothing is hit).
        obj: ``(N,)`` object index (−1 static world or no hit).
        prim: ``(N,)`` primitive id: −2 none, −1 ground, ``b`` box ``b``, ``B + c`` cylinder ``c``.
    """

    t: np.ndarray
    normal: np.ndarray
    material: np.ndarray
    obj: np.ndarray
    prim: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.t)

    def points(self, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """``(N, 3)`` hit points (``inf`` rows where nothing was hit)."""
        return origin[None, :] + dirs * self.t[:, None]


def _intersect_ground(ground: Ground, origin: np.ndarray, dirs: np.ndarray,
                      max_t: float) -> tuple[np.ndarray, np.ndarray]:
    """Distances to ``z = plane(x, y) + roughness(x, y)`` and the surface normals.

    The plane is intersected exactly; the (cm-scale, smooth) roughness is added by one fixed-point
    step ``p_z − plane(p) = roughness(p)``, and tilts the normal by its gradient.
    """
    n = np.array([-ground.gx, -ground.gy, 1.0])
    denom = dirs @ n  # (N,)
    base = ground.z0 - origin @ n
    t = np.full(len(dirs), np.inf)
    normal = np.zeros((len(dirs), 3))
    ok = np.flatnonzero(denom < -1e-9)
    if ok.size:
        tt = base / denom[ok]
        near = (tt > 0) & (tt <= max_t * 1.05)
        ok, tt = ok[near], tt[near]
    if not ok.size:
        return t, normal
    p = origin + dirs[ok] * tt[:, None]
    h, hx, hy = ground.roughness_and_gradient(p[:, 0], p[:, 1])
    tt = (base + h) / denom[ok]
    good = (tt > EPS_T) & (tt <= max_t)
    t[ok[good]] = tt[good]
    nn = np.stack([-ground.gx - hx, -ground.gy - hy, np.ones_like(hx)], 1)
    normal[ok] = nn / np.linalg.norm(nn, axis=1, keepdims=True)
    return t, normal


def _box_hits(center, size, yaw, origin, dirs):
    """Entry distance (``inf`` if missed or the origin is inside) and normals of one box for rays ``dirs``."""
    n = len(dirs)
    return _box_pair_hits(np.broadcast_to(center, (n, 3)), np.broadcast_to(size, (n, 3)), np.full(n, float(yaw)),
                          np.asarray(origin, dtype=np.float64), np.asarray(dirs, dtype=np.float64))


def _box_pair_hits(center, size, yaw, origin, dirs):
    """Slab test of ray ``i`` against box ``i``: ``center`` ``(P, 3)``, ``size`` ``(P, 3)``, ``yaw`` ``(P,)``, one
    ``origin`` ``(3,)``, ``dirs`` ``(P, 3)``. Returns entry distances ``(P,)`` (``inf``: missed or the origin
    is inside) and world normals ``(P, 3)`` (zero where missed)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rx, ry, rz = origin[0] - center[:, 0], origin[1] - center[:, 1], origin[2] - center[:, 2]
    # box frame (R = yaw rotation about z): o = Rᵀ (origin − center), d = Rᵀ dir; one column per axis
    o = (c * rx + s * ry, -s * rx + c * ry, rz)
    d = (c * dirs[:, 0] + s * dirs[:, 1], -s * dirs[:, 0] + c * dirs[:, 1], dirs[:, 2])
    tmin = np.full(len(dirs), -np.inf)
    tmax = np.full(len(dirs), np.inf)
    axis = np.zeros(len(dirs), np.int8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            half = 0.5 * size[:, k]
            inv = 1.0 / d[k]
            t1 = (-half - o[k]) * inv
            t2 = (half - o[k]) * inv
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            par = d[k] == 0  # parallel to the slab: inside it → unbounded, outside → miss
            if par.any():
                inside = np.abs(o[k]) <= half
                lo = np.where(par, np.where(inside, -np.inf, np.inf), lo)
                hi = np.where(par, np.where(inside, np.inf, -np.inf), hi)
            later = lo > tmin  # entry axis: the latest entry (first axis on ties)
            axis[later] = k
            tmin = np.where(later, lo, tmin)
            np.minimum(tmax, hi, out=tmax)
    hit = (tmax >= tmin) & (tmin > EPS_T)
    t = np.where(hit, tmin, np.inf)
    normal = np.zeros((len(dirs), 3))
    h = np.flatnonzero(hit)
    if h.size:
        ax = axis[h]
        sign = -np.sign(np.choose(ax, [d[0][h], d[1][h], d[2][h]]))
        nx, ny = np.where(ax == 0, sign, 0.0), np.where(ax == 1, sign, 0.0)
        normal[h, 0] = c[h] * nx - s[h] * ny
        normal[h, 1] = s[h] * nx + c[h] * ny
        normal[h, 2] = np.where(ax == 2, sign, 0.0)
    return t, normal


def _cylinder_hits(base, radius, height, origin, dirs):
    """Entry distance and normals of one vertical finite cylinder (side wall and both caps) for rays ``dirs``."""
    n = len(dirs)
    return _cylinder_pair_hits(np.broadcast_to(base, (n, 3)), np.full(n, float(radius)), np.full(n, float(height)),
                               np.asarray(origin, dtype=np.float64), np.asarray(dirs, dtype=np.float64))


def _cylinder_pair_hits(base, radius, height, origin, dirs):
    """Ray ``i`` against vertical cylinder ``i`` (``base`` ``(P, 3)`` bottom-disc centre, ``radius``, ``height``
    ``(P,)``): entry distances ``(P,)`` and normals ``(P, 3)``."""
    o = origin[None, :] - base
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
    r2 = radius ** 2
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    c = ox ** 2 + oy ** 2 - r2
    disc = b * b - 4 * a * c
    t_side = np.full(len(dirs), np.inf)
    ok = (disc >= 0) & (a > 1e-12)
    if ok.any():
        ts = (-b[ok] - np.sqrt(disc[ok])) / (2 * a[ok])
        z = oz[ok] + ts * dz[ok]
        good = (ts > EPS_T) & (z >= 0) & (z <= height[ok])
        t_side[ok] = np.where(good, ts, np.inf)
    t_cap = np.full(len(dirs), np.inf)
    cap_sign = np.zeros(len(dirs))
    with np.errstate(divide="ignore", invalid="ignore"):
        for zc, sign in ((0.0, -1.0), (height, 1.0)):
            tc = (zc - oz) / dz
            px, py = ox + tc * dx, oy + tc * dy
            good = (tc > EPS_T) & (px * px + py * py <= r2) & (tc < t_cap)
            t_cap = np.where(good, tc, t_cap)
            cap_sign = np.where(good, sign, cap_sign)
    t = np.minimum(t_side, t_cap)
    normal = np.zeros_like(dirs)
    side = np.isfinite(t_side) & (t_side <= t_cap)
    if side.any():
        p = o[side] + dirs[side] * t_side[side, None]
        normal[side, :2] = p[:, :2] / radius[side, None]
    cap = np.isfinite(t_cap) & ~side
    normal[cap, 2] = cap_sign[cap]
    return t, normal


def _candidate_pairs(az_sorted, order, el, lo, hi, el_lo, el_hi, everywhere):
    """``(prim (M,), ray (M,))``: rays with azimuth in ``[lo_p, hi_p)`` (also shifted by ±2π; all rays where
    ``everywhere_p``) and elevation in ``[el_lo_p, el_hi_p]`` (± 1e-7), for every primitive ``p``."""
    N = len(az_sorted)
    shifts = np.array([0.0, -2 * np.pi, 2 * np.pi])
    i0 = np.searchsorted(az_sorted, (lo[:, None] + shifts).ravel()).reshape(-1, 3)
    i1 = np.searchsorted(az_sorted, (hi[:, None] + shifts).ravel()).reshape(-1, 3)
    i0[everywhere] = [0, 0, 0]
    i1[everywhere] = [N, 0, 0]
    counts = np.maximum(i1 - i0, 0).ravel()
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    seg = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    pos = i0.ravel()[seg] + (np.arange(total) - first[seg])
    prim, ray = seg // 3, order[pos]
    e = el[ray]
    keep = (e >= el_lo[prim] - 1e-7) & (e <= el_hi[prim] + 1e-7)
    return prim[keep], ray[keep]


def _elevation_bounds(oz, d_min, d_max, z_lo, z_hi):
    """Elevation interval (rad) of a vertical prism seen from height ``oz`` (footprint distances
    ``d_min``..``d_max``; straight up/down included when the sensor is above/below the footprint)."""
    dlo = np.maximum(d_min, 1e-9)
    el_hi = np.arctan2(z_hi - oz, np.where(z_hi > oz, dlo, d_max))
    el_lo = np.arctan2(z_lo - oz, np.where(z_lo < oz, dlo, d_max))
    above = d_min <= 0.0
    el_hi = np.where(above & (z_hi > oz), np.pi / 2, el_hi)
    el_lo = np.where(above & (z_lo < oz), -np.pi / 2, el_lo)
    return el_lo, el_hi


def cast_rays(origin: np.ndarray, dirs: np.ndarray, *, ground: Ground | None, prims: Primitives,
              max_range_m: float = np.inf) -> Hits:
    """First hit of each ray ``origin + t · dirs[i]`` (world frame).

    Rays are tested only against the primitives whose angular bounds contain them (all pairs at once,
    vectorised); the nearest hit wins, ties go to the ground, then to the lower primitive id.

    Args:
        origin: ``(3,)`` sensor position (m).
        dirs: ``(N, 3)`` unit ray directions.
        ground: the ground surface (``None``: no ground).
        prims: boxes and cylinders of the scene at this instant.
        max_range_m: hits beyond this distance are ignored.
    """
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    dirs = np.asarray(dirs, dtype=np.float64)
    if dirs.ndim != 2 or dirs.shape[1] != 3:
        raise ValueError(f"dirs must be (N, 3), got {dirs.shape}")
    N = len(dirs)
    t = np.full(N, np.inf)
    normal = np.zeros((N, 3))
    material = np.full(N, -1, np.int64)
    obj = np.full(N, -1, np.int64)
    prim = np.full(N, -2, np.int64)
    if ground is not None:
        tg, ng = _intersect_ground(ground, origin, dirs, max_range_m)
        hit = np.isfinite(tg)
        t[hit], normal[hit], material[hit], prim[hit] = tg[hit], ng[hit], ASPHALT, -1

    az = np.arctan2(dirs[:, 1], dirs[:, 0])
    el = np.arcsin(np.clip(dirs[:, 2], -1, 1))
    order = np.argsort(az, kind="stable")
    az_sorted = az[order]
    oz = origin[2]
    B, C = prims.num_boxes, prims.num_cylinders
    pair_t, pair_n, pair_p, pair_r = [], [], [], []
    if B:
        ctr, sz, yaw = prims.box_center, prims.box_size, prims.box_yaw
        cy, sy = np.cos(yaw), np.sin(yaw)
        hl, hw = 0.5 * sz[:, 0], 0.5 * sz[:, 1]
        sl = np.array([1.0, 1.0, -1.0, -1.0])
        sw = np.array([1.0, -1.0, 1.0, -1.0])
        corner_x = ctr[:, 0, None] + cy[:, None] * hl[:, None] * sl - sy[:, None] * hw[:, None] * sw  # (B, 4)
        corner_y = ctr[:, 1, None] + sy[:, None] * hl[:, None] * sl + cy[:, None] * hw[:, None] * sw
        rel_x, rel_y = corner_x - origin[0], corner_y - origin[1]
        ox, oy = origin[0] - ctr[:, 0], origin[1] - ctr[:, 1]
        gap_l = np.maximum(np.abs(cy * ox + sy * oy) - hl, 0.0)
        gap_w = np.maximum(np.abs(-sy * ox + cy * oy) - hw, 0.0)
        d_min = np.hypot(gap_l, gap_w)  # horizontal distance of the origin to the footprint (0 inside)
        d_max = np.sqrt(rel_x ** 2 + rel_y ** 2).max(1)
        az_c = np.arctan2(ctr[:, 1] - origin[1], ctr[:, 0] - origin[0])
        daz = np.mod(np.arctan2(rel_y, rel_x) - az_c[:, None] + np.pi, 2 * np.pi) - np.pi
        el_lo, el_hi = _elevation_bounds(oz, d_min, d_max, ctr[:, 2] - 0.5 * sz[:, 2], ctr[:, 2] + 0.5 * sz[:, 2])
        near = np.flatnonzero(d_min <= max_range_m)  # boxes within range
        p_id, r_id = _candidate_pairs(az_sorted, order, el, (az_c + daz.min(1) - 1e-6)[near],
                                      (az_c + daz.max(1) + 1e-6)[near], el_lo[near], el_hi[near], d_min[near] <= 0.0)
        p_id = near[p_id]
        tt, nn = _box_pair_hits(ctr[p_id], sz[p_id], yaw[p_id], origin, dirs[r_id])
        pair_t.append(tt), pair_n.append(nn), pair_p.append(p_id), pair_r.append(r_id)
    if C:
        base, rad, hgt = prims.cyl_base, prims.cyl_radius, prims.cyl_height
        d = np.hypot(base[:, 0] - origin[0], base[:, 1] - origin[1])
        az_c = np.arctan2(base[:, 1] - origin[1], base[:, 0] - origin[0])
        half = np.where(d > rad, np.arcsin(np.minimum(1.0, rad / np.maximum(d, 1e-300))), np.pi)
        d_min = np.maximum(d - rad, 0.0)
        el_lo, el_hi = _elevation_bounds(oz, d_min, d + rad, base[:, 2], base[:, 2] + hgt)
        near = np.flatnonzero(d_min <= max_range_m)  # cylinders within range
        p_id, r_id = _candidate_pairs(az_sorted, order, el, (az_c - half - 1e-6)[near], (az_c + half + 1e-6)[near],
                                      el_lo[near], el_hi[near], d_min[near] <= 0.0)
        p_id = near[p_id]
        tt, nn = _cylinder_pair_hits(base[p_id], rad[p_id], hgt[p_id], origin, dirs[r_id])
        pair_t.append(tt), pair_n.append(nn), pair_p.append(B + p_id), pair_r.append(r_id)
    if pair_t:
        tt, nn, pp, rr = (np.concatenate(x) for x in (pair_t, pair_n, pair_p, pair_r))
        f = np.flatnonzero(np.isfinite(tt))
        if f.size:
            srt = f[np.lexsort((pp[f], tt[f], rr[f]))]  # by ray, then distance, then primitive id
            first = srt[np.r_[True, rr[srt][1:] != rr[srt][:-1]]]
            win = first[tt[first] < t[rr[first]]]
            r, pid = rr[win], pp[win]  # primitive ids: boxes 0 … B−1, then cylinders
            t[r], normal[r], prim[r] = tt[win], nn[win], pid
            material[r] = np.concatenate([prims.box_material, prims.cyl_material])[pid]
            obj[r] = np.concatenate([prims.box_object, prims.cyl_object])[pid]
    t[t > max_range_m] = np.inf
    miss = ~np.isfinite(t)
    material[miss], obj[miss], prim[miss] = -1, -1, -2
    normal[miss] = 0.0
    # Normals face the sensor.
    flip = np.einsum("ij,ij->i", normal, dirs) > 0
    normal[flip] *= -1
    return Hits(t, normal, material, obj, prim)
