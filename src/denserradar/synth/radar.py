"""4D radar tensor synthesis: scatterers on visible surfaces → ``(D, R, E, A)`` power.

Signal model (per frame). Each scatterer ``k`` has a complex amplitude ``c_k = √P_k · e^{jφ_k}``
(random phase φ_k: speckle), a fractional range index ρ_k, a wrapped fractional Doppler index δ_k
and an angular position quantised to a sub-grid cell ``(m_e, m_a)`` (spacing ≤
``angular_subgrid_deg``). The complex cube is the sum of separable rank-1 terms::

    Y[d, r, e, a] = Σ_k c_k · Dir_D(d − δ_k) · Dir_2R(r − ρ_k) · He[e, m_e(k)] · Ha[a, m_a(k)]  + noise

* ``Dir_N(x) = e^{−jπx(N−1)/N} sin(πx) / (N sin(πx/N))`` is the response of an *unwindowed* FFT
  (K-Radar's range and Doppler processing): sinc² with −13.3 dB first sidelobes. The Doppler one is
  periodic over the ``D`` bins, so aliased radial speeds wrap around; the range one is truncated at
  ``range_half_width_bins``.
* ``He``/``Ha`` are windowed (Taylor) λ/2 uniform-linear-array factors evaluated in sine space at the
  grid's degree bins, so beams widen ∝ 1/cos(angle) off boresight, times a cos^n element pattern.
* noise: circular complex Gaussian per cell → noise-only power is exponential (mean = std = N0).

Approximations (documented, not hidden): angles are quantised to the sub-grid (≤ half a beam);
the planar array is treated as two separable linear arrays (azimuth steering ``sin(az)`` instead of
``cos(el)·sin(az)``: ≤ 5 % error in sine space inside ±18° elevation); the range sinc is cut where
its sidelobe falls 10 dB under the noise floor (at least ``range_half_width_bins``).

Power is ``P_k = K · σ_k / R_k⁴ · attenuation`` with ``K`` fixed by the anchor target of
:class:`~denserradar.synth.config.RadarConfig`. The cube is rendered in range chunks: per chunk the
range/Doppler responses of the scatterers are accumulated per *occupied* angular sub-cell
(``index_add``), then the two angular responses are applied as real matrix products over the occupied
sub-cells only (empty sub-cells contribute exact zeros, so skipping them leaves the result unchanged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from denserradar.geometry.grid import RadarGrid


# ------------------------------------------------------------------------------- point-spread
def dirichlet(x: np.ndarray, n: int) -> np.ndarray:
    """Complex response of an ``n``-point unwindowed DFT at offset ``x`` (bins) from the tone.

    ``|dirichlet(0, n)| = 1``; zeros at non-zero integers; first sidelobe ``≈ −13.26 dB`` at ±1.43.
    Periodic with period ``n``. Returns complex64 for float32 input, else complex128.
    """
    x = np.asarray(x)
    if x.dtype != np.float32:
        x = x.astype(np.float64)
    s_den = n * np.sin(x * (np.pi / n))
    near = np.abs(s_den) < 1e-6
    mag = np.sin(np.pi * x) / np.where(near, 1.0, s_den)
    if near.any():  # at multiples of n the limit is ±1
        mag = np.where(near, np.cos(np.pi * x) / np.cos(x * (np.pi / n)), mag)
    return mag * np.exp((-1j * np.pi * (n - 1) / n) * x)


def taylor_weights(n_elements: int, sidelobe_db: float) -> np.ndarray:
    """Taylor window (n̄ = 4) of ``n_elements`` with sidelobes ``sidelobe_db`` below the peak."""
    from scipy.signal.windows import taylor

    if n_elements < 2:
        raise ValueError(f"n_elements must be >= 2, got {n_elements}")
    return taylor(n_elements, nbar=4, sll=sidelobe_db, norm=False)


def array_factor(delta_u: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Real (signed) amplitude response of a λ/2-spaced symmetric linear array.

    ``AF(Δu) = Σ_n w_n cos(π (n − (N−1)/2) Δu) / Σ_n w_n`` with ``Δu = sin(angle) − sin(steer)``;
    ``AF(0) = 1``.
    """
    delta_u = np.asarray(delta_u, dtype=np.float64)
    pos = np.arange(len(weights)) - (len(weights) - 1) / 2.0
    return np.cos(np.pi * delta_u[..., None] * pos) @ weights / weights.sum()


# ------------------------------------------------------------------------------- angular model
@dataclass
class AngularSubgrid:
    """Scatterer angle quantisation along one grid axis (fractional *stored* indices)."""

    oversampling: int  # sub-cells per grid bin
    margin_bins: int  # bins of margin outside the field of view on each side
    positions: np.ndarray  # (M,) fractional stored index of each sub-cell centre

    @classmethod
    def build(cls, n_bins: int, bin_step_deg: float, *, subgrid_deg: float, margin_deg: float) -> AngularSubgrid:
        if n_bins < 1 or bin_step_deg == 0 or subgrid_deg <= 0 or margin_deg < 0:
            raise ValueError(f"bad sub-grid: n_bins={n_bins}, bin_step_deg={bin_step_deg}, "
                             f"subgrid_deg={subgrid_deg}, margin_deg={margin_deg}")
        q = max(1, math.ceil(abs(bin_step_deg) / subgrid_deg - 1e-9))
        margin = math.ceil(margin_deg / abs(bin_step_deg) - 1e-9)
        m = np.arange(q * (n_bins + 2 * margin))
        return cls(q, margin, -margin - 0.5 + (m + 0.5) / q)

    @property
    def size(self) -> int:
        return len(self.positions)

    def cell_of(self, fractional_index: np.ndarray) -> np.ndarray:
        """Sub-cell of each fractional index (−1 outside the sub-grid)."""
        m = np.floor((np.asarray(fractional_index) + self.margin_bins + 0.5) * self.oversampling).astype(np.int64)
        return np.where((m >= 0) & (m < self.size), m, -1)


@dataclass
class ArrayResponse:
    """Amplitude responses of the two angular axes.

    Attributes:
        elevation: ``(E, M_e)`` float32, response of grid elevation bin ``e`` to a scatterer in
            elevation sub-cell ``m`` (array factor × element pattern).
        azimuth: ``(A, M_a)`` float32.
        sub_elevation, sub_azimuth: the sub-grids.
    """

    elevation: np.ndarray
    azimuth: np.ndarray
    sub_elevation: AngularSubgrid
    sub_azimuth: AngularSubgrid

    @classmethod
    def build(cls, grid: RadarGrid, *, azimuth_elements: int, elevation_elements: int, azimuth_sidelobe_db: float,
              elevation_sidelobe_db: float, element_pattern_exponent: float, subgrid_deg: float,
              margin_deg: float) -> ArrayResponse:
        _, _, E, A = grid.shape
        sub_e = AngularSubgrid.build(E, grid.elevation_step_deg, subgrid_deg=subgrid_deg, margin_deg=margin_deg)
        sub_a = AngularSubgrid.build(A, grid.azimuth_step_deg, subgrid_deg=subgrid_deg, margin_deg=margin_deg)
        _, el_sub, _ = grid.index_to_polar(0, sub_e.positions, 0)
        _, _, az_sub = grid.index_to_polar(0, 0, sub_a.positions)

        def response(bins_deg, sub_deg, n_el, sll):
            du = np.sin(np.deg2rad(bins_deg))[:, None] - np.sin(np.deg2rad(sub_deg))[None, :]
            af = array_factor(du, taylor_weights(n_el, sll))
            # two-way element pattern: power cos^(2n) → amplitude cos^n
            elem = np.cos(np.deg2rad(np.clip(sub_deg, -89.0, 89.0))) ** element_pattern_exponent
            return (af * elem[None, :]).astype(np.float32)

        return cls(response(grid.elevation_deg, el_sub, elevation_elements, elevation_sidelobe_db),
                   response(grid.azimuth_deg, az_sub, azimuth_elements, azimuth_sidelobe_db), sub_e, sub_a)


# ------------------------------------------------------------------------------- rendering
SINGLE_THREAD_CELLS = 4_000_000  # cubes smaller than this render on one torch thread
@dataclass
class Scatterers:
    """Point scatterers of one frame (radar frame).

    Attributes:
        range_m: ``(K,)`` range (m).
        radial_velocity_mps: ``(K,)`` radial velocity (m/s, positive receding), not yet wrapped.
        sub_elevation, sub_azimuth: ``(K,)`` angular sub-cell indices (see :class:`AngularSubgrid`).
        power: ``(K,)`` expected peak-cell power (linear, same unit as the noise power).
        kind: ``(K,)`` int8 tag (0 surface, 1 ground-bounce ghost, 2 wall ghost, 3 double bounce,
            4 clutter, 5 leakage) for diagnostics.
    """

    range_m: np.ndarray
    radial_velocity_mps: np.ndarray
    sub_elevation: np.ndarray
    sub_azimuth: np.ndarray
    power: np.ndarray
    kind: np.ndarray

    def __len__(self) -> int:
        return len(self.range_m)

    @classmethod
    def concat(cls, parts: list[Scatterers]) -> Scatterers:
        names = ("range_m", "radial_velocity_mps", "sub_elevation", "sub_azimuth", "power", "kind")
        return cls(*[np.concatenate([getattr(p, n) for p in parts]) for n in names])

    def select(self, mask: np.ndarray) -> Scatterers:
        return Scatterers(self.range_m[mask], self.radial_velocity_mps[mask], self.sub_elevation[mask],
                          self.sub_azimuth[mask], self.power[mask], self.kind[mask])


def render_power(scatterers: Scatterers, grid: RadarGrid, response: ArrayResponse, *, noise_power: float,
                 rng: np.random.Generator, range_half_width_bins: int = 16, range_chunk_bins: int = 32,
                 phases: np.ndarray | None = None) -> np.ndarray:
    """The ``(D, R, E, A)`` float32 power cube of ``scatterers`` plus thermal noise (module docstring).

    Args:
        noise_power: mean noise power per cell (0: noise-free, for tests).
        rng: source of the scatterer phases and the noise.
        range_half_width_bins: range sinc truncation (bins each side of the scatterer); strong
            scatterers keep their sidelobes further, until 10 dB below ``noise_power``.
        range_chunk_bins: range bins rendered at once.
        phases: ``(K,)`` scatterer phases (rad) instead of random ones.
    """
    import torch

    if range_half_width_bins < 1 or range_chunk_bins < 1:
        raise ValueError("range_half_width_bins and range_chunk_bins must be >= 1")
    if noise_power < 0:
        raise ValueError(f"noise_power must be >= 0, got {noise_power}")
    D, R, E, A = grid.shape
    Ma = response.sub_azimuth.size
    K = len(scatterers)
    ok = (scatterers.sub_elevation >= 0) & (scatterers.sub_azimuth >= 0) & (scatterers.power > 0)
    rho = grid.range_index(scatterers.range_m)
    ok &= (rho > -range_half_width_bins - 0.5) & (rho < R - 0.5 + range_half_width_bins)
    if phases is None:
        phases = rng.uniform(0, 2 * np.pi, K)
    sc = scatterers.select(ok)
    rho, phases = rho[ok], np.asarray(phases)[ok]
    delta = grid.doppler_index(grid.wrap_doppler(sc.radial_velocity_mps))
    amp = np.sqrt(sc.power) * np.exp(1j * phases)
    # Doppler response of every scatterer: (K, D), periodic → wrap-around is built in.
    hd = (dirichlet((np.arange(D)[None, :] - delta[:, None]).astype(np.float32), D) *
          amp[:, None].astype(np.complex64))
    cell = (sc.sub_elevation * Ma + sc.sub_azimuth).astype(np.int64)
    # Range sinc truncation per scatterer: at least ``range_half_width_bins``, and wide enough that
    # the cut-off sidelobe is 10 dB under the noise floor (|Dir(W)|² ≈ 1/(πW)²), so strong targets
    # keep their full sidelobe skirt instead of showing a hard edge.
    W_k = np.full(len(rho), float(range_half_width_bins))
    if noise_power > 0:
        W_k = np.clip(np.ceil(np.sqrt(10.0 * sc.power / noise_power) / np.pi), range_half_width_bins, 2 * R)

    # Small cubes (mini: 1.6 M cells) run faster on one thread: the per-chunk products are too small
    # to amortise thread hand-offs, and oversubscribed cores make it much worse.
    threads = torch.get_num_threads()
    if D * R * E * A < SINGLE_THREAD_CELLS and threads > 1:
        torch.set_num_threads(1)
    try:
        return _render_chunks(hd, rho, W_k, cell, grid, response, noise_power, rng, range_chunk_bins)
    finally:
        torch.set_num_threads(threads)


def _render_chunks(hd, rho, W_k, cell, grid, response, noise_power, rng, range_chunk_bins) -> np.ndarray:
    """Range-chunked accumulation (see the module docstring): ``hd`` (K, D) Doppler responses × amplitude,
    ``rho`` (K,) range indices, ``W_k`` (K,) range truncation, ``cell`` (K,) angular sub-cells."""
    import torch

    D, R, E, A = grid.shape
    Ma = response.sub_azimuth.size
    noise_gen = torch.Generator().manual_seed(int(rng.integers(0, 2 ** 62)))
    he_np = response.elevation  # (E, Me)
    ha_np = response.azimuth  # (A, Ma)
    out = np.empty((D, R, E, A), dtype=np.float32)
    for r0 in range(0, R, range_chunk_bins):
        r1 = min(R, r0 + range_chunk_bins)
        C = r1 - r0
        idx = np.flatnonzero((rho > r0 - W_k - 0.5) & (rho < r1 - 1 + W_k + 0.5))
        if idx.size:
            x = (np.arange(r0, r1)[None, :] - rho[idx][:, None]).astype(np.float32)  # (Kc, C)
            hr = dirichlet(x, 2 * R)
            hr[np.abs(x) > W_k[idx, None] + 0.5] = 0
            resp = torch.from_numpy(hd[idx])[:, :, None] * torch.from_numpy(hr)[:, None, :]  # (Kc, D, C)
            # real and imaginary parts interleaved: (Kc, D·C·2), contiguous (fast index_add)
            resp = torch.view_as_real(resp).reshape(len(idx), 2 * D * C)
            # accumulate per *occupied* angular sub-cell only (sums in index order, as before)
            cells, inv = np.unique(cell[idx], return_inverse=True)
            U = torch.zeros((len(cells), 2 * D * C), dtype=torch.float32)
            U.index_add_(0, torch.from_numpy(inv.astype(np.int64)), resp)
            u_e, u_a = np.divmod(cells, Ma)  # sorted by (elevation, azimuth) sub-cell
            e_starts = np.flatnonzero(np.r_[True, u_e[1:] != u_e[:-1]])
            e_bounds = np.r_[e_starts, len(u_e)]
            # azimuth response per occupied elevation sub-cell, over its occupied azimuth sub-cells
            V = torch.empty((len(e_starts), A, 2 * D * C), dtype=torch.float32)
            for j in range(len(e_starts)):
                s0, s1 = e_bounds[j], e_bounds[j + 1]
                torch.matmul(torch.from_numpy(ha_np[:, u_a[s0:s1]]), U[s0:s1], out=V[j])
            he_c = torch.from_numpy(he_np[:, u_e[e_starts]])
            Y = (he_c @ V.reshape(len(e_starts), A * 2 * D * C)).reshape(E, A, D * C, 2)
        else:
            Y = torch.zeros((E, A, D * C, 2), dtype=torch.float32)
        if noise_power > 0:  # circular complex Gaussian: each component has variance N0 / 2
            # drawn in the (…, re/im, D·C) order as always (same stream), added to the interleaved cube
            noise = torch.randn((E, A, 2, D * C), generator=noise_gen, dtype=torch.float32)
            Y = torch.add(Y, noise.permute(0, 1, 3, 2), alpha=float(np.sqrt(noise_power / 2.0)))
        P = torch.addcmul(Y[..., 0] * Y[..., 0], Y[..., 1], Y[..., 1]).reshape(E, A, D, C)
        out[:, r0:r1] = P.permute(2, 3, 0, 1).numpy()
    return out


# ------------------------------------------------------------------------------- scatterers
def backscatter_coefficient(cos_incidence: np.ndarray, *, diffuse: np.ndarray, diffuse_exponent: np.ndarray,
                            specular: np.ndarray, specular_width_deg: np.ndarray) -> np.ndarray:
    """σ⁰ (m²/m²) = diffuse · cos(i)^n + specular · exp(−(i / width)²), per patch (arrays broadcast)."""
    c = np.clip(cos_incidence, 0.0, 1.0)
    inc_deg = np.rad2deg(np.arccos(c))
    return diffuse * c ** diffuse_exponent + specular * np.exp(-(inc_deg / specular_width_deg) ** 2)


def radar_constant(*, noise_power: float, anchor_rcs_dbsm: float, anchor_range_m: float,
                   anchor_snr_db: float) -> float:
    """``K`` of ``P = K σ / R⁴``: the anchor target (σ, R) has peak power ``SNR · noise``."""
    return noise_power * 10 ** (anchor_snr_db / 10) * anchor_range_m ** 4 / 10 ** (anchor_rcs_dbsm / 10)


def footprint_spread(range_m: np.ndarray, cos_incidence: np.ndarray, ray_width_rad: float, range_step_m: float,
                     max_scatterers, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Split each ray's patch into sub-scatterers along its range extent.

    A ray of angular width ``w`` hitting a surface at incidence ``i`` covers the ranges
    ``R ± R·w·tan(i)/2`` (capped at 30 m); grazing patches (ground far away) span many range bins.
    Returns ``(source_ray (S,), range_m (S,))``: each ray repeated ``n = clip(⌈extent/step⌉, 1, max)``
    times (``max_scatterers``: int or per-ray array) at uniform random ranges inside its extent;
    the caller splits the ray's power evenly.
    """
    c = np.clip(cos_incidence, 0.02, 1.0)
    extent = np.minimum(range_m * ray_width_rad * np.sqrt(1 - c ** 2) / c, 30.0)
    n = np.clip(np.ceil(extent / range_step_m), 1, max_scatterers).astype(np.int64)
    src = np.repeat(np.arange(len(range_m)), n)
    offs = (rng.random(len(src)) - 0.5) * extent[src]
    return src, range_m[src] + offs
