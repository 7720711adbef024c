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
    """Entry distance (``inf`` if missed or the origin is inside) and normals of one box."""
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    o = R.T @ (origin - center)
    d = dirs @ R  # rows: R^T d
    half = 0.5 * size
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    tmin_axes = np.minimum(t1, t2)
    tmax_axes = np.maximum(t1, t2)
    # Rays parallel to a slab: inside the slab → unbounded, outside → miss.
    par = d == 0
    if par.any():
        inside = np.abs(o)[None, :].repeat(len(d), 0) <= half
        tmin_axes = np.where(par, np.where(inside, -np.inf, np.inf), tmin_axes)
        tmax_axes = np.where(par, np.where(inside, np.inf, -np.inf), tmax_axes)
    axis = np.argmax(tmin_axes, axis=1)
    tmin = tmin_axes[np.arange(len(d)), axis]
    tmax = tmax_axes.min(axis=1)
    hit = (tmax >= tmin) & (tmin > EPS_T)
    t = np.where(hit, tmin, np.inf)
    n_local = np.zeros_like(d)
    n_local[np.arange(len(d)), axis] = -np.sign(d[np.arange(len(d)), axis])
    return t, n_local @ R.T


def _cylinder_hits(base, radius, height, origin, dirs):
    """Entry distance and normals of a vertical finite cylinder (side wall and both caps)."""
    o = origin - base
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    a = dx * dx + dy * dy
    b = 2 * (o[0] * dx + o[1] * dy)
    c = o[0] ** 2 + o[1] ** 2 - radius ** 2
    disc = b * b - 4 * a * c
    t_side = np.full(len(dirs), np.inf)
    ok = (disc >= 0) & (a > 1e-12)
    if ok.any():
        ts = (-b[ok] - np.sqrt(disc[ok])) / (2 * a[ok])
        z = o[2] + ts * dz[ok]
        good = (ts > EPS_T) & (z >= 0) & (z <= height)
        t_side[ok] = np.where(good, ts, np.inf)
    t_cap = np.full(len(dirs), np.inf)
    cap_sign = np.zeros(len(dirs))
    with np.errstate(divide="ignore", invalid="ignore"):
        for zc, sign in ((0.0, -1.0), (height, 1.0)):
            tc = (zc - o[2]) / dz
            px, py = o[0] + tc * dx, o[1] + tc * dy
            good = (tc > EPS_T) & (px * px + py * py <= radius ** 2) & (tc < t_cap)
            t_cap = np.where(good, tc, t_cap)
            cap_sign = np.where(good, sign, cap_sign)
    t = np.minimum(t_side, t_cap)
    normal = np.zeros_like(dirs)
    side = np.isfinite(t_side) & (t_side <= t_cap)
    if side.any():
        p = o + dirs[side] * t_side[side, None]
        normal[side, :2] = p[:, :2] / radius
    cap = np.isfinite(t_cap) & ~side
    normal[cap, 2] = cap_sign[cap]
    return t, normal


def cast_rays(origin: np.ndarray, dirs: np.ndarray, *, ground: Ground | None, prims: Primitives,
              max_range_m: float = np.inf) -> Hits:
    """First hit of each ray ``origin + t · dirs[i]`` (world frame).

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

    def candidates(az_lo: float, az_hi: float, d_min: float, d_max: float, z_lo: float,
                   z_hi: float) -> np.ndarray:
        """Rays inside the angular bounds of a vertical prism (footprint distances d_min..d_max)."""
        if d_min > max_range_m:
            return np.zeros(0, np.int64)
        dlo = max(d_min, 1e-9)
        el_hi = np.arctan2(z_hi - oz, dlo if z_hi > oz else d_max)
        el_lo = np.arctan2(z_lo - oz, dlo if z_lo < oz else d_max)
        if d_min <= 0.0:  # the sensor is above / below the footprint: straight up or down is inside
            el_hi = np.pi / 2 if z_hi > oz else el_hi
            el_lo = -np.pi / 2 if z_lo < oz else el_lo
        if d_min <= 0.0:
            sel = np.arange(N)
        else:
            idx = []
            for shift in (0.0, -2 * np.pi, 2 * np.pi):
                i0, i1 = np.searchsorted(az_sorted, [az_lo + shift, az_hi + shift])
                if i1 > i0:
                    idx.append(order[i0:i1])
            if not idx:
                return np.zeros(0, np.int64)
            sel = np.concatenate(idx) if len(idx) > 1 else idx[0]
        e = el[sel]
        return sel[(e >= el_lo - 1e-7) & (e <= el_hi + 1e-7)]

    def update(sel, tt, nn, mat, ob, pid):
        better = tt < t[sel]
        if better.any():
            s = sel[better]
            t[s], normal[s], material[s], obj[s], prim[s] = tt[better], nn[better], mat, ob, pid

    B = prims.num_boxes
    for b in range(B):
        c, sz, yaw = prims.box_center[b], prims.box_size[b], float(prims.box_yaw[b])
        cy, sy = np.cos(yaw), np.sin(yaw)
        hl, hw = 0.5 * sz[0], 0.5 * sz[1]
        corners = c[:2] + np.array([[cy, sy]]) * np.array([[hl], [hl], [-hl], [-hl]]) + \
            np.array([[-sy, cy]]) * np.array([[hw], [-hw], [hw], [-hw]])
        rel = corners - origin[:2]
        # horizontal distance of the origin to the footprint rectangle (0 inside)
        o_local = np.array([[cy, sy], [-sy, cy]]) @ (origin[:2] - c[:2])
        gap = np.maximum(np.abs(o_local) - [hl, hw], 0.0)
        d_min = float(np.hypot(*gap))
        d_max = float(np.sqrt((rel ** 2).sum(1)).max())
        az_c = np.arctan2(c[1] - origin[1], c[0] - origin[0])
        daz = np.mod(np.arctan2(rel[:, 1], rel[:, 0]) - az_c + np.pi, 2 * np.pi) - np.pi
        sel = candidates(az_c + daz.min() - 1e-6, az_c + daz.max() + 1e-6, d_min, d_max, c[2] - 0.5 * sz[2],
                         c[2] + 0.5 * sz[2])
        if sel.size:
            tt, nn = _box_hits(c, sz, yaw, origin, dirs[sel])
            update(sel, tt, nn, prims.box_material[b], prims.box_object[b], b)
    for k in range(prims.num_cylinders):
        h, r = float(prims.cyl_height[k]), float(prims.cyl_radius[k])
        base = prims.cyl_base[k]
        d = float(np.hypot(base[0] - origin[0], base[1] - origin[1]))
        az_c = np.arctan2(base[1] - origin[1], base[0] - origin[0])
        half = np.arcsin(min(1.0, r / d)) if d > r else np.pi
        sel = candidates(az_c - half - 1e-6, az_c + half + 1e-6, max(d - r, 0.0), d + r, base[2], base[2] + h)
        if sel.size:
            tt, nn = _cylinder_hits(base, r, h, origin, dirs[sel])
            update(sel, tt, nn, prims.cyl_material[k], prims.cyl_object[k], B + k)
    t[t > max_range_m] = np.inf
    miss = ~np.isfinite(t)
    material[miss], obj[miss], prim[miss] = -1, -1, -2
    normal[miss] = 0.0
    # Normals face the sensor.
    flip = np.einsum("ij,ij->i", normal, dirs) > 0
    normal[flip] *= -1
    return Hits(t, normal, material, obj, prim)
