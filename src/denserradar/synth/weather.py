"""Radar weather: precipitation as beam-filling volume backscatter, specific attenuation, radome loss.

* Reflectivity ``Z`` (mm⁶/m³) from the rain rate (``Z = a R^b``) and the liquid-equivalent snowfall
  (``Z = a S^b``, a W-band effective relation); volume reflectivity ``η = π⁵ |K|² Z 10⁻¹⁸ / λ⁴`` (m²/m³) times a Mie correction
  (:class:`~denserradar.synth.config.PrecipitationConfig` has the sources).
* A resolution cell at range ``r`` holds the volume ``r² Ω ΔR`` (``Ω``: beam solid angle), so its RCS is
  ``η r² Ω ΔR`` and the received power ``K η Ω ΔR / r²`` — volume returns fall as ``r⁻²``, not ``r⁻⁴``.
* Specific attenuation ``γ`` (dB/km, one way): rain by ITU-R P.838-3, snow by a power law, fog by
  ITU-R P.840; two-way over the path, plus the wet-radome loss on every return (not on receiver noise).
"""

from __future__ import annotations

import numpy as np

from denserradar.synth.config import PrecipitationConfig, WeatherConditionConfig

SPEED_OF_LIGHT_MPS = 299_792_458.0

# ITU-R P.838-3 (03/2005), Tables 1 and 3: k_H and α_H as Gaussian sums in log10(f / GHz).
_P838_K_H = ([-5.33980, -0.35351, -0.23789, -0.94158], [-0.10008, 1.26970, 0.86036, 0.64552],
             [1.13098, 0.45400, 0.15354, 0.16817], -0.18961, 0.71147)
_P838_ALPHA_H = ([-0.14318, 0.29591, 0.32177, -5.37610, 16.1721], [1.82442, 0.77564, 0.63773, -0.96230, -3.29980],
                 [-0.55187, 0.19822, 0.13164, 1.47828, 3.43990], 0.67849, -1.95537)


def p838_coefficients(frequency_ghz: float) -> tuple[float, float]:
    """``(k, α)`` of ITU-R P.838-3 (horizontal polarisation) at ``frequency_ghz`` (1-1000 GHz)."""
    if not 1.0 <= frequency_ghz <= 1000.0:
        raise ValueError(f"ITU-R P.838 covers 1-1000 GHz, got {frequency_ghz}")
    x = np.log10(frequency_ghz)

    def gauss_sum(table):
        a, b, c, m, off = table
        return sum(ai * np.exp(-((x - bi) / ci) ** 2) for ai, bi, ci in zip(a, b, c)) + m * x + off

    return float(10 ** gauss_sum(_P838_K_H)), float(gauss_sum(_P838_ALPHA_H))


def specific_attenuation_db_per_km(weather: WeatherConditionConfig, phys: PrecipitationConfig) -> float:
    """One-way specific attenuation (dB/km) of rain + snow + fog at the carrier."""
    k, alpha = p838_coefficients(phys.carrier_ghz)
    rain = k * weather.rain_rate_mm_per_h ** alpha if weather.rain_rate_mm_per_h > 0 else 0.0
    snow = (phys.snow_attenuation_coefficient * weather.snow_rate_mm_per_h ** phys.snow_attenuation_exponent
            if weather.snow_rate_mm_per_h > 0 else 0.0)
    fog = phys.fog_attenuation_per_g_m3 * weather.fog_liquid_water_g_per_m3
    return float(rain + snow + fog)


def path_loss_db(range_m, weather: WeatherConditionConfig, phys: PrecipitationConfig) -> np.ndarray:
    """Two-way weather loss (dB) of a return from ``range_m``: ``2 γ r / 1000`` plus the radome loss."""
    return 2 * specific_attenuation_db_per_km(weather, phys) * np.asarray(range_m, dtype=np.float64) / 1000.0 \
        + weather.radome_loss_db


def volume_reflectivity(weather: WeatherConditionConfig, phys: PrecipitationConfig) -> float:
    """``η`` (m²/m³) of the precipitation (rain and snow add), Mie-corrected."""
    lam = SPEED_OF_LIGHT_MPS / (phys.carrier_ghz * 1e9)
    to_eta = np.pi ** 5 * phys.dielectric_factor * 1e-18 / lam ** 4
    eta = 0.0
    if weather.rain_rate_mm_per_h > 0:
        z = phys.rain_z_coefficient * weather.rain_rate_mm_per_h ** phys.rain_z_exponent
        eta += to_eta * z * 10 ** (phys.rain_mie_correction_db / 10)
    if weather.snow_rate_mm_per_h > 0:
        z = phys.snow_z_coefficient * weather.snow_rate_mm_per_h ** phys.snow_z_exponent
        eta += to_eta * z * 10 ** (phys.snow_mie_correction_db / 10)
    return float(eta)


def beam_solid_angle(elevation_weights: np.ndarray, azimuth_weights: np.ndarray) -> float:
    """Integrated two-way power pattern ``∫|AF_e AF_a|² du_e du_a`` (sr, sine space) of λ/2 arrays.

    For one axis ``∫_{-1}^{1} |Σ w_n e^{jπ n u}|² du / (Σw)² = 2 Σw² / (Σw)²`` (orthogonal channels).
    """
    def axis(w):
        w = np.asarray(w, dtype=np.float64)
        return 2 * (w ** 2).sum() / w.sum() ** 2

    return float(axis(elevation_weights) * axis(azimuth_weights))


def volume_power_per_bin(range_m: np.ndarray, *, radar_k: float, eta: float, solid_angle_sr: float,
                         range_step_m: float, loss_db: np.ndarray | float = 0.0, min_range_m: float = 0.5) -> np.ndarray:
    """Mean power per output cell (summed over Doppler) of a beam-filling volume: ``K η Ω ΔR / r² · loss``."""
    r = np.maximum(np.asarray(range_m, dtype=np.float64), min_range_m)
    return radar_k * eta * solid_angle_sr * range_step_m / r ** 2 * 10 ** (-np.asarray(loss_db) / 10)


def doppler_share(grid, *, radar_velocity_world: np.ndarray, R_world_from_radar: np.ndarray, fall_speed_mps: float,
                  spread_mps: float, rng: np.random.Generator, samples: int = 4096) -> np.ndarray:
    """``(D,)`` share of the volume power per Doppler bin (sums to 1).

    Particles fall at ``fall_speed_mps`` (± ``spread_mps``, Gaussian) in still air; their radial speed
    relative to the moving radar is averaged over ``samples`` random directions in the field of view,
    wrapped and spread by the unwindowed Doppler response (Σ_d |Dir(d − δ)|² = 1).
    """
    from denserradar.geometry.grid import polar_to_cartesian
    from denserradar.synth.radar import dirichlet

    D = grid.shape[0]
    el = rng.uniform(grid.elevation_deg.min(), grid.elevation_deg.max(), samples)
    az = rng.uniform(grid.azimuth_deg.min(), grid.azimuth_deg.max(), samples)
    u_w = polar_to_cartesian(1.0, el, az) @ R_world_from_radar.T
    v_fall = fall_speed_mps + spread_mps * rng.standard_normal(samples)
    v_particle = np.zeros((samples, 3))
    v_particle[:, 2] = -v_fall
    v_r = np.einsum("ij,ij->i", v_particle - radar_velocity_world[None, :], u_w)
    delta = grid.doppler_index(grid.wrap_doppler(v_r))
    share = (np.abs(dirichlet(np.arange(D)[None, :] - delta[:, None], D)) ** 2).mean(0)
    return share / share.sum()
