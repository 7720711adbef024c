"""Ego-velocity of the radar from the Doppler of static points (Kellner et al. 2013 style).

Model. A static point in direction ``u`` (unit vector, radar frame) seen by a radar moving with velocity
``v`` (radar frame, m/s) has the radial velocity ``d = -u · v`` (positive = receding, the contract's sign:
the simulator writes ``(v_point - v_radar) · u``). Stacking ``N`` points gives the linear model
``d = -U v``; movers and ghosts are outliers of it. The estimator is RANSAC on 3-point minimal samples
followed by a Cauchy-weighted IRLS refinement on the inliers (M-estimator), returning the velocity, its
covariance ``s² (UᵀWU)⁻¹`` and the inlier (static) mask.

Aliasing. A radar measures ``d`` only modulo its Doppler span ``2 v_max`` (K-Radar: 64 × 0.0604 =
3.865 m/s, ``±1.93 m/s``; the synthetic ``mini`` grid has the same span). At 10 m/s almost every static
point is wrapped, several times. With ``span_mps`` given, every measurement is *unwrapped* against a
velocity prior ``v0``: ``d_i = m_i + k_i span`` with ``k_i = round((-u_i · v0 - m_i) / span)``, which is
exact while the prior's radial error ``|u_i · (v - v0)|`` stays below half a span (1.9 m/s: the previous
frame's estimate 0.1 s earlier is far closer than that). Without a prior (first frame, or when the prior
explains fewer points than it should), a global search finds one: a grid over forward and lateral speed
(``|vx| <= max_speed_mps``, ``|vy| <= max_lateral_mps``, ``vz = 0``) scored by the number of points whose
*wrapped* residual ``wrap(m_i + u_i · v)`` is within the inlier threshold, refined on a finer grid. The
wrapped residual is periodic only per direction, so points spread in azimuth make the true velocity the
unique best grid cell; with all points near boresight the span-periodic copies ``v + k span`` tie and the
search keeps the one of smallest speed (documented limitation: such a frame needs a prior).
Without ``span_mps`` the measurements are taken as unaliased (a radar with enough span, or tests).

Repeated measurements. A network that outputs sub-cells of the native radar cells (DenserRadar: 2 × 2 × 2
per cell) gives every sub-cell point of a native cell the *same* Doppler value, the cell's: one
measurement repeated up to 8 times, at positions up to a quarter cell away from where it was measured.
With ``grid`` given, :func:`estimate_ego_velocity` first collapses such repeats
(:func:`collapse_cell_repeats`): when the Doppler column is constant per native cell, each cell becomes one
measurement at the cell's centre, weighted once; a column that varies inside a cell (a Cartesian cube
CFAR's resampled Doppler) is left as it is. Why (``benchmarks/odometry.md``): the selected sub-cells are
not symmetric about the cell centre (more of them below it), which tilts every direction and biases the
vertical velocity in proportion to the speed; counting the repeats also inflates the inlier counts and
shrinks the covariance by the repetition factor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from denserradar.errors import DataFormatError

#: Points closer than this (m) have no reliable direction (and the origin none at all).
MIN_RANGE_M = 0.5


@dataclass(frozen=True)
class DopplerParams:
    """Settings of :func:`estimate_ego_velocity`.

    Attributes:
        inlier_threshold_mps: largest |residual| of a static point (m/s). Default 0.25 m/s = about one
            Doppler bin of the ``mini`` grid (0.24 m/s) and four of K-Radar's (0.06 m/s): quantisation to
            one bin alone gives a ±half-bin error.
        ransac_iterations: minimal-sample hypotheses.
        min_inliers: fewer static points than this = no estimate (``ok`` False).
        max_speed_mps, max_lateral_mps, search_step_mps: the global search over (vx, vy) for aliased
            data without a usable prior (30 m/s = 108 km/h forward or backward).
        search_points: points the search scores (a random subset; the search is O(points × cells)).
        ransac_points: RANSAC scores its hypotheses on a random subset of this many points; the inlier
            mask and the IRLS refinement then use every point.
        prior_min_inlier_share: a prior explaining fewer than this share of the points that the previous
            frame's estimate explained triggers the global search too (see :func:`estimate_ego_velocity`).
            An alias ``v + Δ`` with ``u · Δ ≈ span`` over part of the field of view can explain about half
            the static points, so the share must stay well above 0.5.
        seed: RNG seed of RANSAC and the subsets (results are deterministic).
    """

    inlier_threshold_mps: float = 0.25
    ransac_iterations: int = 60
    min_inliers: int = 8
    max_speed_mps: float = 30.0
    max_lateral_mps: float = 3.0
    search_step_mps: float | None = None  # default: the inlier threshold
    search_points: int = 800
    ransac_points: int = 2000
    prior_min_inlier_share: float = 0.75
    seed: int = 0

    def __post_init__(self):
        if self.inlier_threshold_mps <= 0 or self.ransac_iterations < 1 or self.min_inliers < 3:
            raise ValueError("inlier_threshold_mps > 0, ransac_iterations >= 1 and min_inliers >= 3 required")
        if self.max_speed_mps <= 0 or self.max_lateral_mps < 0 or self.search_points < 3 or self.ransac_points < 3:
            raise ValueError("max_speed_mps > 0, max_lateral_mps >= 0, search_points and ransac_points >= 3 required")


@dataclass(frozen=True)
class EgoVelocity:
    """Result of :func:`estimate_ego_velocity`.

    Attributes:
        velocity_mps: ``(3,)`` radar velocity in the radar frame (m/s); NaN when ``ok`` is False.
        covariance: ``(3, 3)`` its covariance (m²/s²); NaN when not ``ok``.
        inliers: ``(N,)`` bool, the points consistent with a static world (False for rejected rows).
        radial_mps: ``(N,)`` the unwrapped radial velocities used (= the input without aliasing).
        residual_std_mps: robust spread of the inlier residuals (m/s).
        searched: the global (aliasing) search ran.
        ok: enough static points for an estimate.
    """

    velocity_mps: np.ndarray
    covariance: np.ndarray
    inliers: np.ndarray
    radial_mps: np.ndarray
    residual_std_mps: float
    searched: bool
    ok: bool
    independent_inliers: int | None = None  # inlier measurements after collapsing repeats (None: every row)

    @property
    def num_inliers(self) -> int:
        return int(self.inliers.sum())

    @property
    def num_independent_inliers(self) -> int:
        """Inlier *measurements*: native cells when repeats were collapsed, else :attr:`num_inliers`."""
        return self.num_inliers if self.independent_inliers is None else int(self.independent_inliers)


def wrap(values, span_mps: float) -> np.ndarray:
    """Alias ``values`` into ``[-span/2, span/2)``."""
    return np.mod(np.asarray(values, dtype=np.float64) + span_mps / 2, span_mps) - span_mps / 2


def unwrap_with_prior(directions: np.ndarray, measured_mps: np.ndarray, prior_mps: np.ndarray,
                      span_mps: float) -> np.ndarray:
    """``(N,)`` radial velocities ``m_i + k_i span`` closest to the prior's prediction ``-u_i · v0``."""
    predicted = -directions @ np.asarray(prior_mps, dtype=np.float64)
    return measured_mps + span_mps * np.round((predicted - measured_mps) / span_mps)


def _directions(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rng = np.linalg.norm(xyz, axis=1)
    usable = rng >= MIN_RANGE_M
    u = np.zeros_like(xyz)
    u[usable] = xyz[usable] / rng[usable, None]
    return u, usable


def _fit(u: np.ndarray, d: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Weighted LSQ of ``d = -U v`` (``lstsq``: rank-deficient sets give the minimum-norm solution)."""
    A, b = -u, d
    if w is not None:
        s = np.sqrt(w)
        A, b = A * s[:, None], b * s
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _ransac(u: np.ndarray, d: np.ndarray, p: DopplerParams, rng: np.random.Generator) -> np.ndarray:
    """Inlier mask (over all points) of the best 3-point hypothesis (most inliers on a subset of
    ``ransac_points``, then smallest truncated squared residual)."""
    u_all, d_all = u, d
    if len(d) > p.ransac_points:
        pick = rng.choice(len(d), p.ransac_points, replace=False)
        u, d = u[pick], d[pick]
    n = len(d)
    best, best_key = None, (-1, np.inf)
    for _ in range(p.ransac_iterations):
        idx = rng.choice(n, 3, replace=False)
        A = -u[idx]
        if abs(np.linalg.det(A)) < 1e-3:  # nearly coplanar directions: no unique 3D velocity
            continue
        v = np.linalg.solve(A, d[idx])
        r = np.abs(d + u @ v)
        inl = r <= p.inlier_threshold_mps
        key = (int(inl.sum()), float(np.sum(np.minimum(r, p.inlier_threshold_mps) ** 2)))
        if key[0] > best_key[0] or (key[0] == best_key[0] and key[1] < best_key[1]):
            best, best_key = inl, key
    if best is None or best_key[0] < 3:  # every sample degenerate (e.g. one direction): plain LSQ
        v = _fit(u, d)
    else:
        v = _fit(u[best], d[best])
    return np.abs(d_all + u_all @ v) <= p.inlier_threshold_mps


def _irls(u: np.ndarray, d: np.ndarray, inl: np.ndarray, p: DopplerParams, iterations: int = 5):
    """Cauchy-weighted refinement on the inliers; returns (v, inlier mask, weights of those inliers)."""
    c = p.inlier_threshold_mps  # Cauchy scale: residuals at the threshold get half weight
    v = _fit(u[inl], d[inl])
    for _ in range(iterations):
        r = d + u @ v
        new = np.abs(r) <= p.inlier_threshold_mps
        if new.sum() < 3:
            break
        inl = new
        v = _fit(u[inl], d[inl], 1.0 / (1.0 + (r[inl] / c) ** 2))
    r = d + u @ v
    inl = np.abs(r) <= p.inlier_threshold_mps
    return v, inl, 1.0 / (1.0 + (r[inl] / c) ** 2)


def search_velocity(directions: np.ndarray, measured_mps: np.ndarray, span_mps: float,
                    params: DopplerParams = DopplerParams(), *, rng: np.random.Generator | None = None
                    ) -> tuple[np.ndarray, int]:
    """Global search for ``(vx, vy, 0)`` explaining most *wrapped* measurements (see module docstring).

    Returns ``(velocity (3,), number of points within the threshold on the scored subset)``."""
    rng = rng or np.random.default_rng(params.seed)
    u, m = directions, measured_mps
    if len(m) > params.search_points:
        pick = rng.choice(len(m), params.search_points, replace=False)
        u, m = u[pick], m[pick]
    thr = params.inlier_threshold_mps
    step = params.search_step_mps or thr

    def best_of(vx: np.ndarray, vy: np.ndarray) -> tuple[np.ndarray, int]:
        gx, gy = np.meshgrid(vx, vy, indexing="ij")
        cand = np.stack([gx.ravel(), gy.ravel()], 1)  # (C, 2)
        counts = np.zeros(len(cand), dtype=np.int64)
        cost = np.zeros(len(cand))
        u2, m32 = u[:, :2].T.astype(np.float32), m.astype(np.float32)
        for s in range(0, len(cand), 256):  # chunks of candidates × all points, float32
            r = m32[None, :] + cand[s:s + 256].astype(np.float32) @ u2
            r = np.abs(r - np.float32(span_mps) * np.rint(r * np.float32(1.0 / span_mps)))
            counts[s:s + 256] = (r <= thr).sum(1)
            cost[s:s + 256] = np.minimum(r, thr).sum(1)
        # most points within the threshold; ties: smaller truncated cost, then smaller speed
        order = np.lexsort((np.hypot(cand[:, 0], cand[:, 1]), cost, -counts))
        return np.array([*cand[order[0]], 0.0]), int(counts[order[0]])

    vx = np.arange(-params.max_speed_mps, params.max_speed_mps + step / 2, step)
    vy = np.arange(-params.max_lateral_mps, params.max_lateral_mps + step / 2, step) if params.max_lateral_mps else np.zeros(1)
    coarse, _ = best_of(vx, vy)
    fine = step / 5
    return best_of(coarse[0] + np.arange(-step, step + fine / 2, fine),
                   coarse[1] + np.arange(-step, step + fine / 2, fine) if params.max_lateral_mps else np.zeros(1))


def collapse_cell_repeats(xyz: np.ndarray, doppler_mps: np.ndarray, grid) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """One measurement per native cell when the Doppler column is constant per cell (see the module docstring).

    Args:
        xyz: ``(N, 3)`` points, radar frame (m).
        doppler_mps: ``(N,)`` their Doppler values (NaN = none).
        grid: the radar's native :class:`~denserradar.geometry.grid.RadarGrid`.

    Returns:
        ``None`` when nothing repeats (no native cell holds two points with a finite Doppler) or when the
        column varies inside some cell; else ``(xyz_m (M, 3), doppler_m (M,), inverse (N,))``: one row per
        native cell at its centre with its value, then the rows outside the grid or without Doppler as they
        were; ``inverse[i]`` is the row of point ``i``.
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    dop = np.asarray(doppler_mps, dtype=np.float64).ravel()
    finite = np.all(np.isfinite(xyz), axis=1) & np.isfinite(dop)
    cell = np.zeros((len(dop), 3), dtype=np.int64)
    inside = np.zeros(len(dop), bool)
    if finite.any():
        cell[finite], inside[finite] = grid.cartesian_to_cell(xyz[finite])
    use = finite & inside
    idx = np.flatnonzero(use)
    flat = np.ravel_multi_index(cell[idx].T, grid.spatial_shape)
    uniq, first, inv = np.unique(flat, return_index=True, return_inverse=True)
    if len(uniq) == len(idx):
        return None
    lo = np.full(len(uniq), np.inf)
    hi = np.full(len(uniq), -np.inf)
    np.minimum.at(lo, inv, dop[idx])
    np.maximum.at(hi, inv, dop[idx])
    if np.any(lo != hi):
        return None
    rest = np.flatnonzero(~use)
    out_xyz = np.concatenate([grid.index_to_cartesian(cell[idx[first]].astype(np.float64)), xyz[rest]])
    out_dop = np.concatenate([lo, dop[rest]])
    inverse = np.empty(len(dop), dtype=np.int64)
    inverse[idx] = inv
    inverse[rest] = len(uniq) + np.arange(len(rest))
    return out_xyz, out_dop, inverse


def estimate_ego_velocity(xyz: np.ndarray, doppler_mps: np.ndarray, *, span_mps: float | None = None,
                          prior_mps: np.ndarray | None = None, params: DopplerParams = DopplerParams(),
                          expected_inliers: int | None = None, source: str | None = None,
                          grid=None) -> EgoVelocity:
    """Radar ego-velocity of one frame from its points' Doppler (see the module docstring).

    Args:
        xyz: ``(N, 3)`` points, radar frame (m).
        doppler_mps: ``(N,)`` measured radial velocity (m/s, positive receding); NaN rows are ignored.
        span_mps: the unambiguous Doppler span ``2 v_max`` (``RadarGrid``: ``D × doppler_step``) when the
            measurements wrap; ``None``: unaliased.
        prior_mps: ``(3,)`` a velocity guess (e.g. the previous frame's) to unwrap against.
        expected_inliers: inlier measurements the prior should explain (the previous frame's
            :attr:`EgoVelocity.num_independent_inliers`); fewer than ``prior_min_inlier_share`` of it, or a
            failed fit, triggers the global search.
        source: file or frame named in errors.
        grid: the native radar grid: repeated per-cell measurements are collapsed first
            (:func:`collapse_cell_repeats`); the returned masks and radial velocities are per point again.

    Raises:
        DataFormatError: shapes differ, or no point has a finite Doppler value.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    dop = np.asarray(doppler_mps, dtype=np.float64).ravel()
    if xyz.ndim != 2 or xyz.shape[1] != 3 or len(dop) != len(xyz):
        raise DataFormatError(source, f"ego-velocity needs (N, 3) points and (N,) Doppler, got {xyz.shape} "
                                      f"and {dop.shape}")
    n = len(dop)
    nan3 = np.full(3, np.nan)
    if grid is not None and n and np.isfinite(dop).any():
        collapsed = collapse_cell_repeats(xyz, dop, grid)
        if collapsed is not None:
            cxyz, cdop, inverse = collapsed
            e = estimate_ego_velocity(cxyz, cdop, span_mps=span_mps, prior_mps=prior_mps, params=params,
                                      expected_inliers=expected_inliers, source=source)
            return EgoVelocity(e.velocity_mps, e.covariance, e.inliers[inverse], e.radial_mps[inverse],
                               e.residual_std_mps, e.searched, e.ok, independent_inliers=e.num_inliers)

    def failed(radial, searched=False):
        return EgoVelocity(nan3.copy(), np.full((3, 3), np.nan), np.zeros(n, bool), radial, float("nan"),
                           searched, False)

    if n and not np.isfinite(dop).any():
        raise DataFormatError(source, "the Doppler column is all NaN (a cube CFAR without a Doppler cube?): "
                                      "ego-velocity needs radial velocities")
    u_all, usable = _directions(xyz)
    usable &= np.isfinite(dop) & np.all(np.isfinite(xyz), axis=1)
    idx = np.flatnonzero(usable)
    radial = dop.copy()
    if len(idx) < params.min_inliers:
        return failed(radial)
    u, m = u_all[idx], dop[idx]
    rng = np.random.default_rng(params.seed)

    def solve(d):
        inl = _ransac(u, d, params, rng)
        if inl.sum() < 3:
            return None
        return _irls(u, d, inl, params)

    searched = False
    result = None
    if span_mps is None:
        d = m
        result = solve(d)
    else:
        if prior_mps is not None and np.all(np.isfinite(prior_mps)):
            d = unwrap_with_prior(u, m, prior_mps, span_mps)
            result = solve(d)
            want = params.prior_min_inlier_share * (expected_inliers or 0)
            if result is not None and result[1].sum() < max(want, params.min_inliers):
                result = None
        if result is None:
            searched = True
            guess, _ = search_velocity(u, m, span_mps, params, rng=rng)
            d = unwrap_with_prior(u, m, guess, span_mps)
            result = solve(d)
        if result is not None:  # re-unwrap against the refined estimate, refit once
            d = unwrap_with_prior(u, m, result[0], span_mps)
            result = _irls(u, d, result[1], params)
    if result is None or result[1].sum() < params.min_inliers:
        return failed(radial, searched)
    v, inl_sub, w = result
    radial[idx] = d
    inliers = np.zeros(n, bool)
    inliers[idx[inl_sub]] = True
    # covariance s² (Aᵀ W A)⁻¹ with A = -U of the inliers, s² the weighted residual variance
    A = -u[inl_sub]
    r = d[inl_sub] - A @ v
    dof = max(1, len(r) - 3)
    s2 = float(np.sum(w * r ** 2) / dof)
    normal = (A * w[:, None]).T @ A
    try:
        cov = s2 * np.linalg.inv(normal)
    except np.linalg.LinAlgError:
        cov = np.full((3, 3), np.inf)
    return EgoVelocity(v, cov, inliers, radial, float(np.sqrt(s2)), searched, True)


__all__ = ["DopplerParams", "EgoVelocity", "MIN_RANGE_M", "collapse_cell_repeats", "estimate_ego_velocity",
           "search_velocity", "unwrap_with_prior", "wrap"]
