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
(``|vx| <= max_speed_mps``, ``|vy| <= max_lateral_mps``, ``vz = 0``) scored by the truncated cost of the
*wrapped* residuals ``wrap(m_i + u_i · v)`` (each point counts at most the inlier threshold; MSAC, not the
inlier count, see :func:`search_velocity`), the best few basins refined on a finer grid. The
wrapped residual is periodic only per direction, so points spread in azimuth make the true velocity the
unique best grid cell; with all points near boresight the span-periodic copies ``v + k span`` tie and the
search keeps the one of smallest speed (documented limitation: such a frame needs a prior). When the search
runs because a prior explained too few points, its answer replaces the prior's fit only when it is clearly
better (``switch_margin``): a frame that nothing fits well must not move the track to another alias.
Without ``span_mps`` the measurements are taken as unaliased (a radar with enough span, or tests).

Repeated measurements. A network that outputs sub-cells of the native radar cells (DenserRadar: 2 × 2 × 2
per cell) gives every sub-cell point of a native cell the *same* Doppler value, the cell's: one
measurement repeated up to 8 times, at positions up to a quarter cell away from where it was measured.
With ``grid`` given, :func:`estimate_ego_velocity` first collapses such repeats
(:func:`collapse_cell_repeats`): when the Doppler column is constant per native cell, each cell becomes one
measurement at the cell's centre, weighted once; a column that varies inside a cell (a Cartesian cube
CFAR's resampled Doppler) is not collapsed but weighted (``DopplerParams.cell_weights``): in every decision
about *which* points are static — the aliasing search, RANSAC's consensus, the hysteresis and the inlier counts
that track the frame — each point counts ``1 / (points in its native cell)``, so that a native cell is one vote
however many points resample it (:func:`cell_repeat_weights`); the refinement on the chosen inliers stays the
plain Cauchy-weighted fit over points (weighting it too cost precision: the cube CA-CFAR's velocity RMSE rose
on 9 of 12 worlds where nothing was wrong, 0.59 → 0.70 m/s on one), and its covariance counts native cells.
Why (``benchmarks/odometry.md``):
the selected sub-cells are not symmetric about the cell centre (more of them below it), which tilts every
direction and biases the vertical velocity in proportion to the speed; counting the repeats also inflates the
inlier counts and shrinks the covariance by the repetition factor; and a bright mover resampled into many
points outvotes the static world (measured: a truck and an oncoming car, 922 of a cube CA-CFAR's 1940 points
but 149 of its 657 native cells, gave a heavy-snow world's first frame a velocity of 22 m/s for 1.8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from denserradar.errors import DataFormatError
from denserradar.geometry.grid import wrap_to_span as wrap  # alias into [-span/2, span/2)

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
        search_score: ``"cost"`` (the truncated residual cost, :func:`search_velocity`) or ``"count"`` (the
            points within the threshold, one coarse basin: the estimator before 2026-12-25, kept to reproduce
            ``benchmarks/odometry.md``'s comparison).
        switch_margin: when that search runs with a prior, its velocity replaces the prior's fit only if its
            truncated wrapped cost (:func:`wrapped_cost`) is lower by this share; else the track keeps its
            alias (``None``: the search's answer always replaces it, the estimator before 2026-12-25). An
            alias one span away is ~40 m/s² of acceleration between two 10 Hz frames, so the track should
            rarely move: on a frame where few points fit anything (a burst of movers) an alias can fit about
            as loosely (measured: cost 296.1 against the truth's 298.3) or, with a large mover in view, up to
            ~half better; 0.5 was chosen on a development world (seed 3131) where 0.1 handed one track to an
            alias for its last 13 frames. A prior a whole span off on a spread-out cloud costs several times
            the truth and is still replaced.
        max_accel_mps2, accel_slack_mps: the motion gate of a tracked frame (``max_change_mps`` of
            :func:`estimate_ego_velocity`, applied by :class:`~denserradar.odometry.registration.RadarOdometry`):
            the velocity may change by at most ``max_accel_mps2 · Δt + accel_slack_mps`` from the previous
            frame's. 8 m/s² ≈ 0.8 g, a passenger car's full braking on dry asphalt (tyre-road friction
            μ ≈ 0.8-1, e.g. Bosch Automotive Handbook), and at least its centripetal acceleration in a turn;
            0.2 m/s covers the previous estimate's own error (≤ 0.1 m/s RMS on the development worlds). Why:
            at low speed a large mover's points can outnumber the static ones in a frame, and RANSAC's
            largest consensus is then the mover's (measured on a development world at 0.65 m/s: jumps of
            1.2-2.7 m/s for three frames, ``benchmarks/odometry.md``). ``None``: no gate.
        cell_weights: with a native grid, points whose Doppler varies inside a native cell (not collapsed) vote
            ``1 / (points in that cell)`` in the search, RANSAC and the inlier counts (:func:`cell_repeat_weights`;
            the final fit is unweighted); ``False``: each point is one vote (the estimator before the second change
            of 2026-12-25, kept to reproduce ``benchmarks/odometry.md``).
        planar: fit ``(vx, vy)`` with ``vz = 0`` (a ground vehicle's radar mounted level: the non-holonomic
            model of Kellner et al. 2013, 2-point RANSAC) instead of the full 3D velocity. The vertical component
            is observed only through the points' elevation spread, which is narrow for a detector scored inside
            the LiDAR's rows (``benchmarks/odometry.md``); on a tilted mount or hilly road it is a model error.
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
    search_score: str = "cost"
    switch_margin: float | None = 0.5
    max_accel_mps2: float | None = 8.0
    accel_slack_mps: float = 0.2
    cell_weights: bool = True
    planar: bool = False
    seed: int = 0

    def __post_init__(self):
        if self.inlier_threshold_mps <= 0 or self.ransac_iterations < 1 or self.min_inliers < 3:
            raise ValueError("inlier_threshold_mps > 0, ransac_iterations >= 1 and min_inliers >= 3 required")
        if self.switch_margin is not None and not 0 <= self.switch_margin < 1:
            raise ValueError("switch_margin must be in [0, 1) or None")
        if (self.max_accel_mps2 is not None and not self.max_accel_mps2 > 0) or self.accel_slack_mps < 0:
            raise ValueError("max_accel_mps2 > 0 (or None) and accel_slack_mps >= 0 required")
        if self.search_score not in ("cost", "count"):
            raise ValueError(f"search_score must be 'cost' or 'count', got {self.search_score!r}")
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


def wrapped_cost(directions: np.ndarray, measured_mps: np.ndarray, velocity_mps: np.ndarray, span_mps: float,
                 params: DopplerParams = DopplerParams(), weights: np.ndarray | None = None) -> float:
    """Truncated cost ``Σ_i w_i min(|wrap(m_i + u_i · v)|, thr)`` (m/s) of a velocity on wrapped measurements
    (``weights`` ``(N,)``: per-point votes, :func:`cell_repeat_weights`; ``None``: all 1)."""
    r = np.abs(wrap(np.asarray(measured_mps) + np.asarray(directions) @ np.asarray(velocity_mps), span_mps))
    t = np.minimum(r, params.inlier_threshold_mps)
    return float(t.sum() if weights is None else t @ weights)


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


def _ransac(u: np.ndarray, d: np.ndarray, p: DopplerParams, rng: np.random.Generator, *,
            center: np.ndarray | None = None, radius: float | None = None,
            weights: np.ndarray | None = None) -> np.ndarray:
    """Inlier mask (over all points) of the best 3-point hypothesis (most inliers on a subset of
    ``ransac_points``, then smallest truncated squared residual). With ``center`` and ``radius`` (a motion
    gate: the prior and the largest plausible change from it) only hypotheses within ``radius`` of
    ``center`` compete, the prior itself among them (with fewer than 3 points it explains and no other
    hypothesis inside, every hypothesis competes). ``weights`` ``(N,)``: each point's vote (``None``: 1 each)."""
    u_all, d_all, w = u, d, weights
    if len(d) > p.ransac_points:
        pick = rng.choice(len(d), p.ransac_points, replace=False)
        u, d = u[pick], d[pick]
        w = None if w is None else w[pick]
    n = len(d)
    gated = center is not None and radius is not None
    thr = p.inlier_threshold_mps

    def scored(v):  # (inlier mask, key): more (weighted) inliers, then smaller truncated squared residual
        r = np.abs(d + u @ v)
        inl = r <= thr
        if w is None:
            return inl, (int(inl.sum()), -float(np.sum(np.minimum(r, thr) ** 2)))
        return inl, (float(w[inl].sum()), -float(np.minimum(r, thr) ** 2 @ w))

    best, best_key = None, (-1, -np.inf)
    near, near_key = scored(center) if gated else (None, (-1, -np.inf))  # the prior: a hypothesis inside the gate
    k = 2 if p.planar else 3  # unknowns: (vx, vy) or (vx, vy, vz)
    for _ in range(p.ransac_iterations):
        idx = rng.choice(n, k, replace=False)
        A = -u[idx][:, :k]
        if abs(np.linalg.det(A)) < 1e-3:  # nearly coplanar (collinear) directions: no unique velocity
            continue
        v = np.zeros(3)
        v[:k] = np.linalg.solve(A, d[idx])
        inl, key = scored(v)
        if key > best_key:
            best, best_key = inl, key
        if gated and key > near_key and np.linalg.norm(v - center) <= radius:
            near, near_key = inl, key
    if near is not None and near_key[0] >= 3:
        best, best_key = near, near_key
    if best is None or best_key[0] < 3:  # every sample degenerate (e.g. one direction): plain LSQ
        v = _fit(u, d, w)
    else:
        v = _fit(u[best], d[best], None if w is None else w[best])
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
                    params: DopplerParams = DopplerParams(), *, rng: np.random.Generator | None = None,
                    basins: int = 6, weights: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Global search for ``(vx, vy, 0)`` explaining the *wrapped* measurements best (see module docstring).

    Each candidate ``v`` is scored by the truncated residual cost ``Σ_i min(|wrap(m_i + u_i · v)|, thr)``
    (MSAC: Torr & Zisserman 2000), lowest best; ties go to more points within ``thr``, then to the smaller
    speed. Not the inlier count: an alias ``v + Δ`` with ``|Δ|`` near one span fits every point of a
    ~50° azimuth band to within a Doppler bin, loosely, and a count with a one-bin threshold can rank that
    loose fit above the true velocity's tight one (measured on a DenserRadar cloud concentrated in such a
    band: 1,447 points within 0.25 m/s for the alias against 1,262 for the truth, median |residual| 0.135
    against 0.061 m/s; truncated cost 276 against 232, ``benchmarks/odometry.md``). The coarse grid (step =
    ``search_step_mps``) keeps its ``basins`` best separated cells; each is refined on a 5× finer grid and
    the best refined cell wins (a coarse cell half a step off the truth costs every point up to a quarter
    step, which can hide the true basin behind an alias's at the coarse level only).

    ``weights`` ``(N,)``: each point's vote in the cost and the count (:func:`cell_repeat_weights`; ``None``: 1).

    Returns ``(velocity (3,), (weighted) number of points within the threshold on the scored subset)``."""
    rng = rng or np.random.default_rng(params.seed)
    u, m, w = directions, measured_mps, weights
    if len(m) > params.search_points:
        pick = rng.choice(len(m), params.search_points, replace=False)
        u, m = u[pick], m[pick]
        w = None if w is None else w[pick]
    w32 = None if w is None else w.astype(np.float32)
    thr = params.inlier_threshold_mps
    step = params.search_step_mps or thr
    u2, m32 = u[:, :2].T.astype(np.float32), m.astype(np.float32)
    by_count = params.search_score == "count"
    if by_count:
        basins = 1

    def ranked(cand: np.ndarray, counts: np.ndarray, cost: np.ndarray) -> np.ndarray:
        """Candidate indices, best first."""
        speed = np.hypot(cand[:, 0], cand[:, 1])
        if by_count:  # most points within the threshold, then smaller truncated cost, then smaller speed
            return np.lexsort((speed, cost, -counts))
        # lowest truncated cost (rounded so that float32 sums of exact ties stay ties), then more points
        # within the threshold, then the smaller speed
        return np.lexsort((speed, -counts, np.round(cost, 3)))

    def scored(vx: np.ndarray, vy: np.ndarray):
        gx, gy = np.meshgrid(vx, vy, indexing="ij")
        cand = np.stack([gx.ravel(), gy.ravel()], 1)  # (C, 2)
        counts = np.zeros(len(cand), dtype=np.int64 if w32 is None else np.float64)
        cost = np.zeros(len(cand))
        for s in range(0, len(cand), 256):  # chunks of candidates × all points, float32
            r = m32[None, :] + cand[s:s + 256].astype(np.float32) @ u2
            r = np.abs(r - np.float32(span_mps) * np.rint(r * np.float32(1.0 / span_mps)))
            if w32 is None:
                counts[s:s + 256] = (r <= thr).sum(1)
                cost[s:s + 256] = np.minimum(r, thr).sum(1)
            else:
                counts[s:s + 256] = (r <= thr).astype(np.float32) @ w32
                cost[s:s + 256] = np.minimum(r, thr) @ w32
        return cand, counts, cost

    lateral = params.max_lateral_mps > 0
    vx = np.arange(-params.max_speed_mps, params.max_speed_mps + step / 2, step)
    vy = np.arange(-params.max_lateral_mps, params.max_lateral_mps + step / 2, step) if lateral else np.zeros(1)
    cand, counts, cost = scored(vx, vy)
    seeds: list[np.ndarray] = []
    for i in ranked(cand, counts, cost):  # the best coarse cells at least two steps apart
        if all(np.max(np.abs(cand[i] - c)) > 2 * step - 1e-9 for c in seeds):
            seeds.append(cand[i])
            if len(seeds) == basins:
                break
    fine = step / 5
    offsets = np.arange(-step, step + fine / 2, fine)
    winners = []  # each basin's best refined cell: (cell, count, cost)
    for c in seeds:
        fc, fcount, fcost = scored(c[0] + offsets, c[1] + offsets if lateral else np.zeros(1))
        j = ranked(fc, fcount, fcost)[0]
        winners.append((fc[j], fcount[j], fcost[j]))
    wc, wcount, wcost = (np.array(x) for x in zip(*winners))
    b = ranked(wc, wcount, wcost)[0]  # the first of equals: the better coarse basin
    return np.array([*wc[b], 0.0]), int(round(float(wcount[b])))


def cell_repeat_weights(xyz: np.ndarray, doppler_mps: np.ndarray, grid) -> np.ndarray | None:
    """``(N,)`` each point's vote ``1 / (points with a finite Doppler in its native cell)``; 1 for points outside
    the grid or without Doppler; ``None`` when no native cell holds two such points (every vote 1).

    Args:
        xyz: ``(N, 3)`` points, radar frame (m). doppler_mps: ``(N,)`` (NaN = none).
        grid: the radar's native :class:`~denserradar.geometry.grid.RadarGrid`.
    """
    xyz, dop, rows, cells = _native_cells(xyz, doppler_mps, grid)
    flat = np.ravel_multi_index(cells.T, grid.spatial_shape)
    _, inv, counts = np.unique(flat, return_inverse=True, return_counts=True)
    if not counts.size or counts.max() == 1:
        return None
    weights = np.ones(len(dop))
    weights[rows] = 1.0 / counts[inv]
    return weights


def _native_cells(xyz, doppler_mps, grid) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(xyz (N, 3) float64, doppler (N,) float64, rows (M,), cells (M, 3))``: the rows with finite coordinates and
    Doppler inside ``grid``, and the native cell (range, elevation, azimuth indices) of each."""
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    dop = np.asarray(doppler_mps, dtype=np.float64).ravel()
    finite = np.flatnonzero(np.all(np.isfinite(xyz), axis=1) & np.isfinite(dop))
    if not finite.size:
        return xyz, dop, finite, np.zeros((0, 3), dtype=np.int64)
    cells, inside = grid.cartesian_to_cell(xyz[finite])
    return xyz, dop, finite[inside], cells[inside]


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
    xyz, dop, idx, cells = _native_cells(xyz, doppler_mps, grid)
    use = np.zeros(len(dop), bool)
    use[idx] = True
    flat = np.ravel_multi_index(cells.T, grid.spatial_shape)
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
    out_xyz = np.concatenate([grid.index_to_cartesian(cells[first].astype(np.float64)), xyz[rest]])
    out_dop = np.concatenate([lo, dop[rest]])
    inverse = np.empty(len(dop), dtype=np.int64)
    inverse[idx] = inv
    inverse[rest] = len(uniq) + np.arange(len(rest))
    return out_xyz, out_dop, inverse


def estimate_ego_velocity(xyz: np.ndarray, doppler_mps: np.ndarray, *, span_mps: float | None = None,
                          prior_mps: np.ndarray | None = None, params: DopplerParams = DopplerParams(),
                          expected_inliers: int | None = None, source: str | None = None,
                          grid=None, max_change_mps: float | None = None) -> EgoVelocity:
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
            (:func:`collapse_cell_repeats`); the returned masks and radial velocities are per point again. A
            Doppler column that varies inside a cell is weighted instead, one vote per native cell
            (:func:`cell_repeat_weights`, with ``params.cell_weights``).
        max_change_mps: with ``prior_mps``, the largest plausible change of the velocity since the prior (m/s;
            :class:`~denserradar.odometry.registration.RadarOdometry` passes ``max_accel_mps2 · Δt +
            accel_slack_mps``): the robust fit considers only hypotheses that close to the prior (a motion
            gate), unless none is. ``None``: no gate.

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
    point_weights = None  # (N,) each point's vote when a varying Doppler column repeats native cells
    if grid is not None and n and np.isfinite(dop).any():
        collapsed = collapse_cell_repeats(xyz, dop, grid)
        if collapsed is not None:
            cxyz, cdop, inverse = collapsed
            e = estimate_ego_velocity(cxyz, cdop, span_mps=span_mps, prior_mps=prior_mps, params=params,
                                      expected_inliers=expected_inliers, source=source,
                                      max_change_mps=max_change_mps)
            return EgoVelocity(e.velocity_mps, e.covariance, e.inliers[inverse], e.radial_mps[inverse],
                               e.residual_std_mps, e.searched, e.ok, independent_inliers=e.num_inliers)
        if params.cell_weights:
            point_weights = cell_repeat_weights(xyz, dop, grid)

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
    cw = None if point_weights is None else point_weights[idx]  # votes of the usable points

    def votes(mask) -> float:  # inlier measurements: points, or native cells when weighted
        return float(mask.sum()) if cw is None else float(cw[mask].sum())

    if params.planar:  # d = -(u_x v_x + u_y v_y): the z direction no longer enters (fits give v_z = 0)
        u = u.copy()
        u[:, 2] = 0.0
    rng = np.random.default_rng(params.seed)

    has_prior = prior_mps is not None and np.all(np.isfinite(prior_mps))
    gate = dict(center=np.asarray(prior_mps, dtype=np.float64), radius=float(max_change_mps)) \
        if has_prior and max_change_mps is not None else {}

    def solve(d, gated=True):
        inl = _ransac(u, d, params, rng, weights=cw, **(gate if gated else {}))
        if inl.sum() < 3:
            return None
        return _irls(u, d, inl, params)

    searched = False
    result = None
    if span_mps is None:
        d = m
        result = solve(d)
    else:
        tracked = None  # (unwrapped d, fit) of the prior when the search must look elsewhere
        if has_prior:
            d = unwrap_with_prior(u, m, prior_mps, span_mps)
            result = solve(d)
            want = params.prior_min_inlier_share * (expected_inliers or 0)
            if result is not None and votes(result[1]) < max(want, params.min_inliers):
                tracked, result = (d, result), None
        if result is None:
            searched = True
            guess, _ = search_velocity(u, m, span_mps, params, rng=rng, weights=cw)
            d = unwrap_with_prior(u, m, guess, span_mps)
            result = solve(d, gated=False)
            # hysteresis: the search replaces the tracked alias only with a clearly better fit (a hard frame
            # that few points explain must not hand the track to an alias that fits it about as loosely)
            if tracked is not None and params.switch_margin is not None:
                keep = result is None or not (wrapped_cost(u, m, result[0], span_mps, params, cw) <
                                              (1 - params.switch_margin) * wrapped_cost(u, m, tracked[1][0],
                                                                                        span_mps, params, cw))
                if keep:
                    d, result = tracked
        if result is not None:  # re-unwrap against the refined estimate, refit once
            d = unwrap_with_prior(u, m, result[0], span_mps)
            result = _irls(u, d, result[1], params)
    if result is None or votes(result[1]) < params.min_inliers:
        return failed(radial, searched)
    v, inl_sub, w = result
    radial[idx] = d
    inliers = np.zeros(n, bool)
    inliers[idx[inl_sub]] = True
    # covariance s² (Aᵀ W A)⁻¹ with A = -U of the inliers, s² the weighted residual variance
    k = 2 if params.planar else 3  # planar: v_z is fixed at 0, its variance 0
    A = -u[inl_sub][:, :k]
    r = d[inl_sub] - A @ v[:k]
    # independent measurements (native cells when weighted: the repeats' residuals are one cell's) minus unknowns
    dof = max(1.0, votes(inl_sub) - k)
    s2 = float(np.sum(w * r ** 2) / dof)
    normal = (A * w[:, None]).T @ A
    cov = np.zeros((3, 3))
    try:
        cov[:k, :k] = s2 * np.linalg.inv(normal)
    except np.linalg.LinAlgError:
        cov = np.full((3, 3), np.inf)
    return EgoVelocity(v, cov, inliers, radial, float(np.sqrt(s2)), searched, True,
                       independent_inliers=None if cw is None else int(round(votes(inl_sub))))


__all__ = ["DopplerParams", "EgoVelocity", "MIN_RANGE_M", "cell_repeat_weights", "collapse_cell_repeats",
           "estimate_ego_velocity",
           "search_velocity", "unwrap_with_prior", "wrap", "wrapped_cost"]
