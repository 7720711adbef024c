"""Simulator configuration (owned by the synth package).

Every physical parameter of the simulated world lives here with its unit. Values marked *typical*
follow ``shared/docs/radar-physics.md`` (automotive-radar literature), not K-Radar measurements.
Nothing here is tuned to favour any detection method: the radar is calibrated by one anchor
(a 10 dBsm target at 50 m gives ``anchor_snr_db`` above the noise floor) and every other level
follows from R⁻⁴, radar cross-section and the array response.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from denserradar.config import StrictModel

WEATHER_CONDITIONS = ("normal", "overcast", "fog", "rain", "sleet", "lightsnow", "heavysnow")


class MaterialConfig(StrictModel):
    """Scattering of one surface material.

    Radar: backscatter coefficient ``σ⁰(i) = diffuse · cos(i)^diffuse_exponent +
    specular · exp(-(i / specular_width_deg)²)`` (m²/m², incidence ``i`` from the surface normal);
    a surface patch of area ``A`` has RCS ``σ = σ⁰ · A``. LiDAR: Lambertian reflectivity.
    """

    radar_diffuse: float = Field(ge=0)  # σ⁰ of the diffuse part at normal incidence (m²/m²)
    radar_diffuse_exponent: float = Field(1.5, ge=0)  # fall-off cos(i)^n of the diffuse part
    radar_specular: float = Field(0.0, ge=0)  # extra σ⁰ at exactly normal incidence (m²/m²)
    radar_specular_width_deg: float = Field(6.0, gt=0)  # 1/e half width of the specular lobe (deg)
    lidar_reflectivity: float = Field(ge=0, le=1)  # Lambertian albedo at 865 nm (0..1)


def _default_materials() -> dict[str, MaterialConfig]:
    M = MaterialConfig
    return {
        # asphalt: σ⁰ ≈ -19 dB at 10 m, -30 dB at 50 m for a radar 1.2 m high (grazing, typical -30..-20)
        "asphalt": M(radar_diffuse=0.3, radar_diffuse_exponent=1.5, lidar_reflectivity=0.12),
        # kerbs, building walls: concrete, strong only near normal incidence (specular)
        "concrete": M(radar_diffuse=0.05, radar_diffuse_exponent=1.5, radar_specular=8.0,
                      radar_specular_width_deg=5.0, lidar_reflectivity=0.35),
        # car / truck bodies, poles, guard rails: metal; a car totals ~5 dBsm oblique, ~15 dBsm square-on
        "metal": M(radar_diffuse=2.0, radar_diffuse_exponent=1.0, radar_specular=12.0,
                   radar_specular_width_deg=8.0, lidar_reflectivity=0.5),
        # trees, hedges: LiDAR-visible, radar-weak and diffuse
        "vegetation": M(radar_diffuse=0.01, radar_diffuse_exponent=0.5, lidar_reflectivity=0.45),
        # pedestrians, riders: -10..0 dBsm in total
        "human": M(radar_diffuse=0.15, radar_diffuse_exponent=1.0, lidar_reflectivity=0.3),
    }


class SceneConfig(StrictModel):
    """Procedural street: a curving road with buildings, kerbs, rails, poles, trees and traffic."""

    lanes_per_direction: int = Field(2, ge=1, le=4)
    lane_width_m: float = Field(3.5, gt=0)
    sidewalk_width_m: float = Field(4.0, ge=0)  # kerb to building line (m)
    curvature_max_per_m: float = Field(0.006, ge=0)  # peak road curvature (1/m); 0.006 = 167 m radius
    curvature_period_m: float = Field(300.0, gt=0)  # wavelength of the curvature variation (m)
    ground_slope_max: float = Field(0.02, ge=0)  # largest ground gradient (m/m), per axis
    ground_roughness_m: float = Field(0.02, ge=0)  # RMS height of the ground undulation (m)
    building_probability: float = Field(0.75, ge=0, le=1)  # per facade segment
    guard_rail_probability: float = Field(0.35, ge=0, le=1)  # per 20 m road stretch and side
    pole_spacing_m: float = Field(22.0, gt=0)  # mean spacing of street-light poles per side
    tree_spacing_m: float = Field(14.0, gt=0)  # mean spacing of trees per side (where no building)
    parked_car_probability: float = Field(0.35, ge=0, le=1)  # per 7 m parking slot (right side)
    moving_vehicles: int = Field(8, ge=0)  # vehicles on the road (both directions)
    truck_fraction: float = Field(0.2, ge=0, le=1)
    pedestrians: int = Field(8, ge=0)
    cyclists: int = Field(2, ge=0)
    ego_speed_min_mps: float = Field(0.0, ge=0)
    ego_speed_max_mps: float = Field(15.0, ge=0)
    lidar_height_m: float = Field(1.9, gt=0)  # LiDAR above the ground (m)
    frame_rate_hz: float = Field(10.0, gt=0)


class LidarConfig(StrictModel):
    """Ouster OS2-64-like spinning LiDAR."""

    beams: int = Field(64, ge=1)
    vertical_fov_deg: float = Field(22.5, gt=0)  # total, symmetric about the horizon (OS2: ±11.25°)
    columns_mini: int = Field(512, ge=8)  # azimuth steps per revolution, preset mini
    columns_kradar: int = Field(2048, ge=8)  # azimuth steps per revolution, preset kradar (full OS2)
    min_range_m: float = Field(0.8, ge=0)
    max_range_m: float = Field(200.0, gt=0)
    range_noise_m: float = Field(0.02, ge=0)  # 1-σ range noise (m)
    dropout_probability: float = Field(0.005, ge=0, le=1)  # random missing returns (clear air)
    detection_threshold: float = Field(5.0e-6, ge=0)  # min albedo·cos(i)·e^(-2αr)/r² for a return
    write_no_return_points: bool = True  # keep no-return rays as (0,0,0) points, as Ouster PCDs do


class RadarConfig(StrictModel):
    """4D radar: scatterers, array response, noise, clutter and multipath."""

    # --- calibration (the one anchor; everything else follows from physics)
    noise_power: float = Field(1.0e13, gt=0)  # mean thermal-noise power per cell (K-Radar scale)
    anchor_rcs_dbsm: float = 10.0  # RCS of the calibration target (dBsm)
    anchor_range_m: float = Field(50.0, gt=0)  # its range (m)
    anchor_snr_db: float = 30.0  # its peak-cell power over the noise floor (dB; typical 25-35)
    # --- antenna array (uniform λ/2 linear arrays, windowed); beams widen ∝ 1/cos off boresight
    azimuth_elements: int = Field(64, ge=2)  # virtual elements along azimuth
    elevation_elements: int = Field(24, ge=2)  # virtual elements along elevation
    azimuth_sidelobe_db: float = Field(25.0, gt=0)  # Taylor window sidelobe level (dB below peak)
    elevation_sidelobe_db: float = Field(20.0, gt=0)
    element_pattern_exponent: float = Field(1.0, ge=0)  # one-way element gain cos(angle)^n (power)
    # --- sampling of the scene
    angular_subgrid_deg: float = Field(1.0, gt=0)  # scatterer angle quantisation (deg, ≤ half a beam)
    rays_per_bin: int = Field(2, ge=1)  # scene-sampling rays per grid bin and angular axis (jittered)
    fov_margin_deg: float = Field(4.0, ge=0)  # scatterers this far outside the FOV still leak in
    max_footprint_scatterers: int = Field(24, ge=1)  # sub-scatterers spreading a grazing footprint
    min_scatterer_snr_db: float = -30.0  # patches this far below the noise floor are dropped (dB)
    range_kernel_half_width_bins: int = Field(6, ge=1)  # min sinc truncation (bins); strong targets get more
    range_chunk_bins: int = Field(16, ge=1)  # range bins rendered at once (memory vs speed)
    # --- clutter and multipath
    leakage_power_db: float = 45.0  # Tx→Rx coupling at range ≈ 0, zero Doppler, over noise (dB)
    volume_clutter_density_per_m: float = Field(4.0, ge=0)  # diffuse clutter points per metre of range
    volume_clutter_rcs_dbsm: float = -25.0  # mean RCS of one clutter point (dBsm), exponential
    ground_bounce_gain_db: float = -8.0  # mirror ghost below the ground (both legs, dB)
    wall_mirror_gain_db: float = -10.0  # mirror ghost behind large walls (dB)
    double_bounce_gain_db: float = -25.0  # ego↔target ghost at twice the range (dB)
    ghost_min_snr_db: float = 10.0  # only scatterers this far above noise spawn ghosts (dB)
    max_wall_mirrors: int = Field(4, ge=0)  # largest nearby walls used as mirrors


class WeatherConditionConfig(StrictModel):
    """How one ``description.txt`` weather condition changes the physics."""

    lidar_extinction_per_km: float = Field(0.0, ge=0)  # one-way, at 865 nm (fog: 3/visibility)
    lidar_dropout_probability: float = Field(0.0, ge=0, le=1)  # extra missing returns
    lidar_particle_probability: float = Field(0.0, ge=0, le=1)  # spurious near return per ray
    lidar_particle_mean_range_m: float = Field(4.0, gt=0)  # mean range of particle returns (m)
    radar_attenuation_db_per_km: float = Field(0.0, ge=0)  # one-way (two-way applied)
    radar_clutter_factor: float = Field(1.0, ge=0)  # multiplies the volume-clutter density
    ground_radar_factor: float = Field(1.0, ge=0)  # wet roads scatter less diffusely
    ground_lidar_factor: float = Field(1.0, ge=0)  # wet roads return less LiDAR light


def _default_weather() -> dict[str, WeatherConditionConfig]:
    W = WeatherConditionConfig
    return {
        "normal": W(),
        "overcast": W(lidar_extinction_per_km=0.1),
        # visibility ~150 m: α = 3 / V ≈ 20 /km; radar barely affected
        "fog": W(lidar_extinction_per_km=20.0, lidar_dropout_probability=0.02,
                 lidar_particle_probability=0.01, lidar_particle_mean_range_m=6.0,
                 radar_attenuation_db_per_km=0.5, radar_clutter_factor=1.2),
        # ~10 mm/h: 77 GHz ≈ 5 dB/km one way
        "rain": W(lidar_extinction_per_km=2.0, lidar_dropout_probability=0.03,
                  lidar_particle_probability=0.005, lidar_particle_mean_range_m=3.0,
                  radar_attenuation_db_per_km=5.0, radar_clutter_factor=2.0,
                  ground_radar_factor=0.6, ground_lidar_factor=0.5),
        "sleet": W(lidar_extinction_per_km=4.0, lidar_dropout_probability=0.05,
                   lidar_particle_probability=0.01, lidar_particle_mean_range_m=3.0,
                   radar_attenuation_db_per_km=6.0, radar_clutter_factor=2.5,
                   ground_radar_factor=0.6, ground_lidar_factor=0.5),
        "lightsnow": W(lidar_extinction_per_km=3.0, lidar_dropout_probability=0.03,
                       lidar_particle_probability=0.015, lidar_particle_mean_range_m=4.0,
                       radar_attenuation_db_per_km=1.0, radar_clutter_factor=1.5,
                       ground_radar_factor=0.8, ground_lidar_factor=0.8),
        "heavysnow": W(lidar_extinction_per_km=12.0, lidar_dropout_probability=0.08,
                       lidar_particle_probability=0.05, lidar_particle_mean_range_m=5.0,
                       radar_attenuation_db_per_km=3.0, radar_clutter_factor=3.0,
                       ground_radar_factor=0.7, ground_lidar_factor=0.7),
    }


class SynthConfig(StrictModel):
    preset: Literal["mini", "kradar"] = "mini"  # radar grid + LiDAR resolution preset
    sequences: int = Field(2, ge=1)
    frames: int = Field(40, ge=1)  # labelled frames per sequence (10 Hz)
    seed: int = 0
    weather: str = "normal"  # one of WEATHER_CONDITIONS, or "mixed" (drawn per sequence)
    road: str = "urban"  # description.txt road field
    time_of_day: str = "day"  # description.txt time field ("day" / "night": LiDAR ambient only)
    tensor_dtype: Literal["float32", "float64"] = "float32"  # K-Radar stores float64 of float32 values
    lidar_binary: bool = False  # ASCII PCD like K-Radar; binary is smaller and faster
    scene: SceneConfig = Field(default_factory=SceneConfig)
    lidar: LidarConfig = Field(default_factory=LidarConfig)
    radar: RadarConfig = Field(default_factory=RadarConfig)
    materials: dict[str, MaterialConfig] = Field(default_factory=_default_materials)
    weather_conditions: dict[str, WeatherConditionConfig] = Field(default_factory=_default_weather)

    def weather_for(self, name: str) -> WeatherConditionConfig:
        if name not in self.weather_conditions:
            raise ValueError(f"unknown weather {name!r}; choose one of {sorted(self.weather_conditions)}")
        return self.weather_conditions[name]
