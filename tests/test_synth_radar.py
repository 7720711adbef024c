"""Radar kernels of the simulator: point-spread, array factor, rendering, noise statistics."""

import numpy as np
import pytest
import torch

from denserradar.geometry.grid import RadarGrid
from denserradar.synth.radar import (
    ArrayResponse,
    AxisArray,
    Scatterers,
    VolumeReturn,
    array_factor,
    backscatter_coefficient,
    dirichlet,
    dirichlet_rows,
    footprint_spread,
    highpass_gain,
    noise_floor,
    radar_constant,
    render_power,
    taylor_weights,
)

torch.set_num_threads(1)


def tiny_grid():
    """8 Doppler × 40 range × 6 elevation × 10 azimuth bins."""
    return RadarGrid.uniform(n_range=40, range_step_m=0.5, n_elevation=6, elevation_step_deg=3.0, n_azimuth=10,
                             azimuth_step_deg=3.0, n_doppler=8, doppler_step_mps=0.25)


def noise_grid():
    """A larger cube for noise statistics (angle bins are correlated, so a tiny cube has few independent cells)."""
    return RadarGrid.uniform(n_range=200, range_step_m=0.5, n_elevation=6, elevation_step_deg=3.0, n_azimuth=10,
                             azimuth_step_deg=3.0, n_doppler=32, doppler_step_mps=0.25)


def tiny_response(grid, **kw):
    args = {"azimuth_elements": 16, "elevation_elements": 8, "azimuth_sidelobe_db": 25, "elevation_sidelobe_db": 20,
            "element_pattern_exponent": 1.0, "elevation_subgrid_deg": 0.25, "margin_deg": 3.0}
    args.update(kw)
    return ArrayResponse.build(grid, **args)


def point(grid, resp, *, range_m, elevation_deg, azimuth_deg, radial_mps, power=1.0):
    return Scatterers(np.array([range_m]), np.array([radial_mps]), np.array([float(elevation_deg)]),
                      np.array([float(azimuth_deg)]), np.array([power]), np.zeros(1, np.int8))


def peak_gain(resp, el, az, e_idx, a_idx):
    he, ha = resp.beam_response(np.array([el]), np.array([az]))
    return float((he[e_idx, 0] * ha[a_idx, 0]) ** 2)


# ------------------------------------------------------------------------------------- Dirichlet
def naive_dirichlet(x, n):
    k = np.arange(n)
    return np.exp(-2j * np.pi * np.multiply.outer(x, k) / n).sum(-1) / n


def test_dirichlet_hand_values():
    assert dirichlet(np.array([0.0]), 16)[0] == pytest.approx(1.0)
    np.testing.assert_allclose(np.abs(dirichlet(np.array([1.0, 2.0, -3.0]), 16)), 0.0, atol=1e-12)
    # half a bin off: |sin(π/2) / (N sin(π/2N))| → 2/π for large N
    assert abs(dirichlet(np.array([0.5]), 4096)[0]) == pytest.approx(2 / np.pi, rel=1e-5)


def test_dirichlet_matches_naive_dft_sum():
    x = np.linspace(-20.3, 20.7, 301)
    for n in (8, 64, 256):
        np.testing.assert_allclose(dirichlet(x, n), naive_dirichlet(x, n), atol=1e-9)
    np.testing.assert_allclose(dirichlet(x.astype(np.float32), 64), naive_dirichlet(x, 64), atol=2e-5)


def test_dirichlet_first_sidelobe_is_minus_13_db():
    x = np.linspace(1.0, 2.0, 20001)
    level = 10 * np.log10(np.abs(dirichlet(x, 512)) ** 2)
    assert level.max() == pytest.approx(-13.26, abs=0.05)
    assert x[level.argmax()] == pytest.approx(1.43, abs=0.01)


# ------------------------------------------------------------------------------------- array factor
def naive_array_factor(du, weights):
    n = np.arange(len(weights)) - (len(weights) - 1) / 2
    return (weights * np.exp(1j * np.pi * np.multiply.outer(du, n))).sum(-1) / weights.sum()


def test_array_factor_matches_naive_sum_and_is_real():
    w = taylor_weights(16, 25.0)
    du = np.linspace(-1.5, 1.5, 501)
    ref = naive_array_factor(du, w)
    np.testing.assert_allclose(ref.imag, 0, atol=1e-12)
    np.testing.assert_allclose(array_factor(du, w), ref.real, atol=1e-12)
    # uniform weights, hand value: first null at Δu = 2/N
    assert array_factor(np.array([2 / 8]), np.ones(8))[0] == pytest.approx(0.0, abs=1e-12)


def test_taylor_sidelobes_and_beam_widening_off_boresight():
    w = taylor_weights(64, 25.0)
    du = np.linspace(0, 0.5, 50001)
    p_db = 20 * np.log10(np.abs(array_factor(du, w)) + 1e-12)
    first_null = np.argmax(np.diff(p_db) > 0)
    assert p_db[first_null:].max() == pytest.approx(-25.0, abs=0.6)
    # 3 dB beam width in degrees grows as 1/cos(steer) (sine-space array factor)
    def width_deg(steer_deg):
        ang = np.linspace(steer_deg - 5, steer_deg + 5, 20001)
        af = array_factor(np.sin(np.deg2rad(ang)) - np.sin(np.deg2rad(steer_deg)), w)
        above = ang[20 * np.log10(np.abs(af)) > -3.0]
        return above.max() - above.min()
    ratio = width_deg(45.0) / width_deg(0.0)
    assert ratio == pytest.approx(1 / np.cos(np.deg2rad(45.0)), rel=0.02)


def test_real_channels_reproduce_the_array_factor_and_element_pattern():
    w = taylor_weights(16, 25.0)
    bins = np.linspace(-40, 40, 27)
    for n in (16, 15):  # even and odd element counts
        wn = taylor_weights(n, 25.0)
        ax = AxisArray.build(bins, n_elements=n, sidelobe_db=25.0, element_exponent=1.0)
        assert ax.channels == n
        ang = np.array([-37.3, -3.1, 0.0, 0.4, 22.9])
        du = np.sin(np.deg2rad(bins))[:, None] - np.sin(np.deg2rad(ang))[None, :]
        expected = naive_array_factor(du, wn).real * np.cos(np.deg2rad(ang))[None, :]
        np.testing.assert_allclose(ax.response(ang), expected, atol=1e-5)
    # angle gain multiplies the output bins
    g = AxisArray.build(bins, n_elements=16, sidelobe_db=25.0, element_exponent=0.0, angle_gain_exponent=1.0)
    np.testing.assert_allclose(g.response(np.array([0.0]))[:, 0] * np.cos(np.deg2rad(bins)),
                               array_factor(np.sin(np.deg2rad(bins)), w), atol=1e-5)


def test_noise_correlation_equals_the_array_autocorrelation():
    """Beamformed channel noise: corr(b, b') = Σ w² cos(πpΔu) / Σ w² = AF(Δu) with weights w²."""
    w = taylor_weights(16, 25.0)
    bins = np.arange(-8, 9) * 3.0
    ax = AxisArray.build(bins, n_elements=16, sidelobe_db=25.0, element_exponent=1.0)
    du = np.sin(np.deg2rad(bins))[:, None] - np.sin(np.deg2rad(bins))[None, :]
    np.testing.assert_allclose(ax.noise_correlation(), array_factor(du, w ** 2), atol=1e-6)
    # and the rendered cube shows it: power correlation of circular Gaussian = |ρ|²
    grid = noise_grid()
    resp = tiny_response(grid)
    P = render_power(Scatterers.empty(), grid, resp, noise_power=1.0, rng=np.random.default_rng(5)).astype(np.float64)
    _, _, E, A = grid.shape
    for lag in (1, 2):
        emp = np.corrcoef(P[:, :, :, :-lag].ravel(), P[:, :, :, lag:].ravel())[0, 1]
        rho = np.array([resp.azimuth.noise_correlation()[a, a + lag] for a in range(A - lag)])
        assert emp == pytest.approx(np.mean(rho ** 2), abs=0.02)
        emp_e = np.corrcoef(P[:, :, :-lag].ravel(), P[:, :, lag:].ravel())[0, 1]
        rho_e = np.array([resp.elevation.noise_correlation()[e, e + lag] for e in range(E - lag)])
        assert emp_e == pytest.approx(np.mean(rho_e ** 2), abs=0.02)
    # range and Doppler stay white
    assert abs(np.corrcoef(P[:, :-1].ravel(), P[:, 1:].ravel())[0, 1]) < 0.02
    assert abs(np.corrcoef(P[:-1].ravel(), P[1:].ravel())[0, 1]) < 0.02


# ------------------------------------------------------------------------------------- rendering
def naive_render(sc, grid, resp, phases):
    """The module's signal model as a plain 4-deep sum (no chunking, no truncation)."""
    D, R, E, A = grid.shape
    Y = np.zeros((D, R, E, A), complex)
    for k in range(len(sc)):
        rho = grid.range_index(sc.range_m[k])
        delta = grid.doppler_index(grid.wrap_doppler(sc.radial_velocity_mps[k]))
        hd = naive_dirichlet(np.arange(D) - delta, D)
        hr = naive_dirichlet(np.arange(R) - rho, 2 * R)
        he, ha = (r[:, 0] for r in resp.beam_response(sc.elevation_deg[k:k + 1], sc.azimuth_deg[k:k + 1]))
        Y += np.sqrt(sc.power[k]) * np.exp(1j * phases[k]) * np.einsum("d,r,e,a->drea", hd, hr, he, ha)
    return np.abs(Y) ** 2


def test_dirichlet_rows_hand_case_and_reference():
    # ρ = 0 on an integer column: 1 there, 0 at the other integers; ρ = 0.5: |sin(π/2) / (8 sin(π/16))| at c = 0, 1
    got = dirichlet_rows(np.array([0, 1, 2]), np.array([0.0, 0.5]), 8)
    np.testing.assert_allclose(np.abs(got[0]), [1.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.abs(got[1, :2]), 1 / (8 * np.sin(np.pi / 16)), rtol=1e-6)
    # the separable form equals the direct one (and the DFT sum) anywhere, near-integer rows included
    rng = np.random.default_rng(0)
    rho = np.r_[rng.uniform(-30.0, 90.0, 300), 3.0, 7.00002, -2.0, 64.0]
    cols = np.arange(-5, 60)
    ref = naive_dirichlet(cols[None, :] - rho[:, None], 128)
    np.testing.assert_allclose(dirichlet_rows(cols, rho, 128), ref, atol=2e-6)


def test_render_sums_tracks_like_the_naive_reference():
    """Scatterers sharing elevation sub-cell, azimuth and velocity (a patch's range sub-scatterers) are rendered
    as one track: the result is still the naive per-scatterer sum."""
    grid = tiny_grid()
    resp = tiny_response(grid)
    rng = np.random.default_rng(8)
    K = 18
    sc = Scatterers(rng.uniform(0.5, 19.0, K), np.repeat(rng.uniform(-3, 3, 6), 3),
                    np.repeat(rng.uniform(-10, 10, 6), 3), np.repeat(rng.uniform(-16, 16, 6), 3),
                    rng.uniform(0.5, 2.0, K), np.zeros(K, np.int8))
    sc.radial_velocity_mps[-1] += 0.3  # same angles, other Doppler: its own track
    phases = rng.uniform(0, 2 * np.pi, K)
    got = render_power(sc, grid, resp, noise_power=0.0, rng=rng, range_half_width_bins=40, range_chunk_bins=5,
                       phases=phases)
    np.testing.assert_allclose(got, naive_render(sc, grid, resp, phases), rtol=2e-4, atol=2e-5 * got.max())


def test_render_is_the_same_on_one_and_two_threads():
    """Chunks render in parallel on torch's thread count; each chunk's noise has its own seeded generator."""
    grid = tiny_grid()
    resp = tiny_response(grid)
    rng = np.random.default_rng(2)
    sc = Scatterers(rng.uniform(0.5, 19.0, 30), rng.uniform(-3, 3, 30), rng.uniform(-10, 10, 30),
                    rng.uniform(-16, 16, 30), rng.uniform(5.0, 20.0, 30), np.zeros(30, np.int8))
    out = []
    for threads in (1, 2, 1):
        torch.set_num_threads(threads)
        try:
            out.append(render_power(sc, grid, resp, noise_power=1.0, rng=np.random.default_rng(4), range_chunk_bins=6))
        finally:
            torch.set_num_threads(1)
    np.testing.assert_array_equal(out[0], out[1])
    np.testing.assert_array_equal(out[0], out[2])
    assert torch.get_num_threads() == 1


def test_render_matches_naive_reference():
    grid = tiny_grid()
    resp = tiny_response(grid)
    rng = np.random.default_rng(3)
    K = 12
    sc = Scatterers(rng.uniform(0.5, 19.0, K), rng.uniform(-3, 3, K), rng.uniform(-10, 10, K), rng.uniform(-16, 16, K),
                    rng.uniform(0.5, 2.0, K), np.zeros(K, np.int8))
    sc.elevation_deg[:3] = sc.elevation_deg[3]  # some share an elevation sub-cell
    phases = rng.uniform(0, 2 * np.pi, K)
    got = render_power(sc, grid, resp, noise_power=0.0, rng=rng, range_half_width_bins=40, range_chunk_bins=7,
                       phases=phases)
    ref = naive_render(sc, grid, resp, phases)
    np.testing.assert_allclose(got, ref, rtol=2e-4, atol=2e-5 * ref.max())


def test_point_scatterer_peak_bin_and_range_sidelobe():
    grid = tiny_grid()
    resp = tiny_response(grid)
    # on-grid angles and Doppler, half-bin range offset shows the sinc sidelobes in range
    r_idx, e_idx, a_idx, d_idx = 17, 2, 6, 5
    rng_m, el, az = grid.index_to_polar(r_idx + 0.5, e_idx, a_idx)
    sc = point(grid, resp, range_m=rng_m, elevation_deg=el, azimuth_deg=az, radial_mps=grid.doppler_mps[d_idx])
    P = render_power(sc, grid, resp, noise_power=0.0, rng=np.random.default_rng(0))
    d, r, e, a = np.unravel_index(P.argmax(), P.shape)
    assert (d, e, a) == (d_idx, e_idx, a_idx) and r in (r_idx, r_idx + 1)
    profile = P[d_idx, :, e_idx, a_idx]
    true_peak = peak_gain(resp, el, az, e_idx, a_idx)
    # bins at ±0.5 bin get sinc²(0.5) = 4/π² of the peak; the first sidelobes (±1.5) sinc²(1.5): −13.5 dB
    assert profile[r_idx] / true_peak == pytest.approx(4 / np.pi ** 2, rel=1e-3)
    assert 10 * np.log10(profile[r_idx + 2] / true_peak) == pytest.approx(-13.46, abs=0.05)
    assert 10 * np.log10(profile[r_idx - 1] / true_peak) == pytest.approx(-13.46, abs=0.05)
    # sidelobes fall off as 1/x² in power
    assert profile[r_idx + 6] / true_peak == pytest.approx(np.sinc(5.5) ** 2, rel=0.02)


def test_doppler_bin_and_wraparound():
    grid = tiny_grid()  # v_max = 1.0 m/s
    resp = tiny_response(grid)
    rng_m, el, az = grid.index_to_polar(10, 3, 4)
    for v, expected in ((grid.doppler_mps[6], 6), (grid.doppler_mps[1] + 2 * grid.doppler_max_mps, 1),
                        (grid.doppler_mps[2] - 4 * grid.doppler_max_mps, 2)):
        sc = point(grid, resp, range_m=rng_m, elevation_deg=el, azimuth_deg=az, radial_mps=v)
        P = render_power(sc, grid, resp, noise_power=0.0, rng=np.random.default_rng(0))
        assert int(np.unravel_index(P.argmax(), P.shape)[0]) == expected


def test_noise_only_cells_are_exponential():
    grid = noise_grid()
    resp = tiny_response(grid)
    empty = point(grid, resp, range_m=5.0, elevation_deg=0.0, azimuth_deg=0.0, radial_mps=0.0, power=0.0)
    P = render_power(empty, grid, resp, noise_power=2.5e13, rng=np.random.default_rng(1)).astype(np.float64)
    assert P.mean() == pytest.approx(2.5e13, rel=0.02)
    assert P.std() == pytest.approx(P.mean(), rel=0.03)
    # exponential tail: P(power > 3 · mean) = e^-3
    assert (P > 3 * P.mean()).mean() == pytest.approx(np.exp(-3), rel=0.08)


def test_speckle_of_many_scatterers_in_a_cell_is_exponential():
    grid = tiny_grid()
    resp = tiny_response(grid)
    rng = np.random.default_rng(2)
    peaks = []
    rng_m, el, az = grid.index_to_polar(20, 3, 5)
    K = 20
    base = point(grid, resp, range_m=rng_m, elevation_deg=el, azimuth_deg=az, radial_mps=0.0)
    sc = Scatterers(np.full(K, rng_m), np.zeros(K), np.repeat(base.elevation_deg, K), np.repeat(base.azimuth_deg, K),
                    np.full(K, 1.0 / K), np.zeros(K, np.int8))
    for _ in range(300):
        P = render_power(sc, grid, resp, noise_power=0.0, rng=rng, range_half_width_bins=2)
        peaks.append(P[grid.shape[0] // 2, 20, 3, 5])
    peaks = np.array(peaks)
    assert peaks.mean() == pytest.approx(peak_gain(resp, el, az, 3, 5), rel=0.15)
    assert peaks.std() / peaks.mean() == pytest.approx(1.0, abs=0.15)


def test_exact_azimuth_peak_asymmetry_follows_the_array_factor():
    """A target 0.3 bin off a bin centre: the two neighbours differ as the beam says (no angle snapping)."""
    grid = tiny_grid()
    resp = tiny_response(grid)
    rng_m, el, az0 = grid.index_to_polar(10, 3, 5)
    step = abs(grid.azimuth_step_deg)
    for frac in (0.0, 0.3, -0.45):
        az = az0 + frac * step
        sc = point(grid, resp, range_m=rng_m, elevation_deg=el, azimuth_deg=az, radial_mps=0.0)
        P = render_power(sc, grid, resp, noise_power=0.0, rng=np.random.default_rng(0))
        prof = P[grid.shape[0] // 2, 10, 3]
        expected = resp.azimuth.response(np.array([az]))[:, 0] ** 2
        np.testing.assert_allclose(prof / prof.max(), expected / expected.max(), rtol=1e-3, atol=1e-6)
        asym_db = 10 * np.log10(prof[4] / prof[6])
        assert (abs(asym_db) < 0.1) if frac == 0.0 else (abs(asym_db) > 1.0)  # sine space: tiny at 0


def test_noise_floor_follows_range_with_highpass_and_skirt():
    r = np.array([0.0, 1.5, 3.0, 30.0, 100.0])
    assert highpass_gain(np.array([1.5]), 1.5, 1)[0] == pytest.approx(0.5)
    assert highpass_gain(np.array([15.0]), 1.5, 1)[0] == pytest.approx(100 / 101)
    f = noise_floor(r, noise_power=2.0, highpass_corner_m=1.5, highpass_order=1, post_filter_noise_share=0.5,
                    phase_noise_skirt_db=10.0, phase_noise_skirt_range_m=2.0)
    x2 = (100 / 1.5) ** 2
    hand = 2.0 * (0.5 * np.array([0, 0.5, 0.8, 400 / 401, x2 / (1 + x2)]) + 0.5 + 10 / (1 + (r / 2.0) ** 2))
    np.testing.assert_allclose(f, hand)
    # the rendered noise follows the floor bin by bin
    grid = noise_grid()
    resp = tiny_response(grid)
    floor = noise_floor(grid.range_m, noise_power=1.0, highpass_corner_m=3.0, post_filter_noise_share=0.2,
                        phase_noise_skirt_db=6.0, phase_noise_skirt_range_m=1.0)
    P = render_power(Scatterers.empty(), grid, resp, noise_power=floor, rng=np.random.default_rng(2))
    ratio = P.mean(axis=(0, 2, 3)) / floor
    assert abs(ratio.mean() - 1) < 0.02 and ratio.std() < 0.08
    assert floor[0] / floor[100] > 3.0 and 10 * np.log10(P[:, 0].mean() / P[:, 100].mean()) > 4.0


def test_volume_return_adds_power_by_range_and_doppler():
    grid = noise_grid()
    resp = tiny_response(grid)
    D, R, _, _ = grid.shape
    share = np.zeros(D)
    share[: D // 2] = 0.75 / (D // 2)  # 3/4 of the volume power in the lower half of the Doppler bins
    share[D // 2:] = 0.25 / (D - D // 2)
    vol = VolumeReturn(np.linspace(40.0, 0.0, R), share)
    P = render_power(Scatterers.empty(), grid, resp, noise_power=0.5, rng=np.random.default_rng(4), volume=vol)
    m = P.mean(axis=(2, 3))  # (D, R)
    lo, hi = m[: D // 2].mean(0), m[D // 2:].mean(0)  # (R,)
    np.testing.assert_allclose(lo.mean() / (0.5 + share[0] * vol.power_per_bin).mean(), 1.0, rtol=0.04)
    np.testing.assert_allclose(hi.mean() / (0.5 + share[-1] * vol.power_per_bin).mean(), 1.0, rtol=0.04)
    near, far = lo[:50].mean(), lo[150:].mean()  # the range profile follows power_per_bin
    assert near / far == pytest.approx((0.5 + share[0] * vol.power_per_bin[:50]).mean() /
                                       (0.5 + share[0] * vol.power_per_bin[150:]).mean(), rel=0.06)


def test_render_validates_arguments():
    grid = tiny_grid()
    resp = tiny_response(grid)
    sc = point(grid, resp, range_m=5.0, elevation_deg=0.0, azimuth_deg=0.0, radial_mps=0.0)
    with pytest.raises(ValueError):
        render_power(sc, grid, resp, noise_power=-1.0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError):
        render_power(sc, grid, resp, noise_power=1.0, rng=np.random.default_rng(0), range_chunk_bins=0)
    with pytest.raises(ValueError, match="elevation_subgrid_deg"):
        tiny_response(grid, elevation_subgrid_deg=0.5)


# ------------------------------------------------------------------------------------- levels
def test_radar_constant_anchor_gives_the_configured_snr():
    K = radar_constant(noise_power=1e13, anchor_rcs_dbsm=10.0, anchor_range_m=50.0, anchor_snr_db=30.0)
    assert K * 10.0 / 50.0 ** 4 == pytest.approx(1e16)
    # R⁻⁴: twice the range, 1/16 of the power
    assert (K * 10.0 / 100.0 ** 4) / (K * 10.0 / 50.0 ** 4) == pytest.approx(1 / 16)


def test_backscatter_coefficient():
    one = np.ones(1)
    assert backscatter_coefficient(one, diffuse=0.3 * one, diffuse_exponent=1.5 * one, specular=8 * one,
                                   specular_width_deg=5 * one)[0] == pytest.approx(8.3)
    c = np.cos(np.deg2rad([0.0, 30.0, 60.0, 85.0]))
    s0 = backscatter_coefficient(c, diffuse=np.full(4, 0.3), diffuse_exponent=np.full(4, 1.5),
                                 specular=np.zeros(4), specular_width_deg=np.full(4, 5.0))
    np.testing.assert_allclose(s0, 0.3 * c ** 1.5)
    assert np.all(np.diff(s0) < 0)  # grazing surfaces are weak


def test_footprint_spread_covers_the_patch_range_extent():
    rng = np.random.default_rng(0)
    r = np.array([10.0, 40.0])
    cos_i = np.array([1.0, 0.03])
    src, r_sub = footprint_spread(r, cos_i, np.deg2rad(0.5), 0.46, 24, rng)
    assert (src == 0).sum() == 1 and r_sub[src == 0][0] == pytest.approx(10.0)
    extent = 40.0 * np.deg2rad(0.5) * np.sqrt(1 - 0.03 ** 2) / 0.03
    far = r_sub[src == 1]
    assert len(far) == min(24, int(np.ceil(extent / 0.46)))
    assert np.all(np.abs(far - 40.0) <= extent / 2)
