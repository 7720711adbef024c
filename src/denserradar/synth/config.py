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

from denserradar.config import StrictModel, without_defaults

WEATHER_CONDITIONS = ("normal", "overcast", "fog", "rain", "sleet", "lightsnow", "heavysnow")
# Per-sequence weather of a world: "mixed" draws one condition per sequence (default_rng([seed, sequence, 0]),
# with replacement), "cycle" gives sequence i the condition WEATHER_CONDITIONS[i % 7] (every condition once in
# each 7 sequences, and the same streets as a single-weather world of that seed: no draw).
# A comma-separated list of conditions ("normal,rain,heavysnow") gives sequence i the i-th entry (modulo the
# list's length): a chosen mix, with the same streets as a single-weather world of that seed.
WEATHER_MODES = ("mixed", "cycle")


def weather_list(weather: str) -> tuple[str, ...] | None:
    """The entries of a comma-separated per-sequence weather list, or None for one condition or a mode."""
    return tuple(w.strip() for w in weather.split(",")) if "," in weather else None


def sequence_weather(weather: str, sequence_index: int, rng) -> str:
    """The condition of sequence ``sequence_index`` of a world whose ``synth.weather`` is ``weather``."""
    if weather == "mixed":
        return str(rng.choice(WEATHER_CONDITIONS))
    if weather == "cycle":
        return WEATHER_CONDITIONS[sequence_index % len(WEATHER_CONDITIONS)]
    listed = weather_list(weather)
    if listed is not None:
        return listed[sequence_index % len(listed)]
    return weather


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
        # poles, guard rails, sign posts: rough / structured metal
        "metal": M(radar_diffuse=2.0, radar_diffuse_exponent=1.0, radar_specular=12.0,
                   radar_specular_width_deg=8.0, lidar_reflectivity=0.5),
        # trees, hedges: LiDAR-visible, radar-weak and diffuse
        "vegetation": M(radar_diffuse=0.01, radar_diffuse_exponent=0.5, lidar_reflectivity=0.45),
        # pedestrians, riders: -10..0 dBsm in total with their torso centre (see ScatteringCentreConfig)
        "human": M(radar_diffuse=0.08, radar_diffuse_exponent=1.0, lidar_reflectivity=0.3),
        # painted, smooth, curved vehicle panels: almost no diffuse return at 77 GHz (a car is dark except
        # for its scattering centres and the specular flash of flat panels near normal incidence;
        # Bühren & Yang 2006, Kamel et al. 2017); the flash: side ≈ 15 dBsm, rear ≈ 10 dBsm square-on
        "vehicle": M(radar_diffuse=0.01, radar_diffuse_exponent=1.0, radar_specular=8.0,
                     radar_specular_width_deg=5.0, lidar_reflectivity=0.5),
    }


class ScatteringCentreConfig(StrictModel):
    """A point scatterer of an object class with an aspect-dependent RCS lobe.

    ``σ(aspect) = 10^(rcs_dbsm/10) · exp(−(Δ / lobe_width_deg)²)`` for ``|Δ| < 90°`` (0 behind),
    ``Δ`` the angle between the centre's ``facing_deg`` (object frame, 0 = forward, 90 = left) and the
    direction to the radar; ``lobe_width_deg ≥ 180`` is isotropic. Position in fractions of the
    object's label box: ``x·L/2, y·W/2, z·H`` (object frame, z from the ground). ``mirror``: also a
    copy at ``−y`` facing ``−facing_deg`` (left/right pairs).
    """

    name: str
    position: tuple[float, float, float]
    facing_deg: float = 0.0
    rcs_dbsm: float = 0.0
    lobe_width_deg: float = Field(40.0, gt=0)
    mirror: bool = False


def _default_centres() -> dict[str, list[ScatteringCentreConfig]]:
    """Scattering centres per label class at 77 GHz.

    Sources (values chosen inside the ranges they report, not fitted): Bühren & Yang, "Simulation of
    automotive radar target lists using a novel approach of object representation", IEEE IV 2006
    (cars as a few reflection points: wheel houses, bumper corners, licence plates, mirrors);
    Kamel, Peden & Pajusco, "RCS modeling and measurements for automotive radar applications in the
    W band", EuCAP 2017 (car ≈ 10 dBsm front/rear, broadside flash 20–30 dBsm); Matsunami et al.,
    "RCS measurements for vehicles and pedestrian at 26 and 79 GHz", ICSPCS 2012 (cars 10–20 dBsm,
    pedestrian ≈ −10 dBsm); Yamada, Tanaka & Nishikawa, "Radar cross section for pedestrian in 76 GHz
    band", APMC 2005 (−15 … −5 dBsm); Belgiovane & Chen, "Bicycles and human riders backscattering at
    77 GHz for automotive radar", EuCAP 2016 (bicycle + rider −10 … +5 dBsm, broadside peak);
    truck 15–30 dBsm: ``shared/docs/radar-physics.md``.
    """
    S = ScatteringCentreConfig
    car = [S(name="rear bumper corner", position=(-1.0, 0.8, 0.33), facing_deg=145.0, rcs_dbsm=4.0,
             lobe_width_deg=40.0, mirror=True),
           S(name="front bumper corner", position=(1.0, 0.8, 0.3), facing_deg=35.0, rcs_dbsm=3.0,
             lobe_width_deg=40.0, mirror=True),
           S(name="rear plate", position=(-1.0, 0.0, 0.4), facing_deg=180.0, rcs_dbsm=7.0, lobe_width_deg=12.0),
           S(name="front plate", position=(1.0, 0.0, 0.3), facing_deg=0.0, rcs_dbsm=5.0, lobe_width_deg=12.0),
           S(name="rear wheel house", position=(-0.62, 1.0, 0.22), facing_deg=90.0, rcs_dbsm=6.0,
             lobe_width_deg=60.0, mirror=True),
           S(name="front wheel house", position=(0.62, 1.0, 0.22), facing_deg=90.0, rcs_dbsm=6.0,
             lobe_width_deg=60.0, mirror=True),
           S(name="mirror", position=(0.3, 1.1, 0.65), facing_deg=90.0, rcs_dbsm=0.0, lobe_width_deg=50.0,
             mirror=True),
           S(name="tail light dihedral", position=(-0.97, 0.7, 0.55), facing_deg=180.0, rcs_dbsm=3.0,
             lobe_width_deg=30.0, mirror=True)]
    truck = [S(name="rear underride bar", position=(-1.0, 0.0, 0.15), facing_deg=180.0, rcs_dbsm=12.0,
               lobe_width_deg=25.0),
             S(name="rear door corner", position=(-1.0, 1.0, 0.5), facing_deg=150.0, rcs_dbsm=10.0,
               lobe_width_deg=40.0, mirror=True),
             S(name="cab front corner", position=(1.0, 1.0, 0.35), facing_deg=30.0, rcs_dbsm=9.0,
               lobe_width_deg=40.0, mirror=True),
             S(name="front wheel house", position=(0.7, 1.0, 0.12), facing_deg=90.0, rcs_dbsm=9.0,
               lobe_width_deg=60.0, mirror=True),
             S(name="rear axle", position=(-0.55, 1.0, 0.12), facing_deg=90.0, rcs_dbsm=10.0,
               lobe_width_deg=60.0, mirror=True),
             S(name="side rail", position=(0.0, 1.0, 0.3), facing_deg=90.0, rcs_dbsm=8.0, lobe_width_deg=20.0,
               mirror=True),
             S(name="mirror", position=(0.75, 1.15, 0.6), facing_deg=90.0, rcs_dbsm=4.0, lobe_width_deg=50.0,
               mirror=True)]
    pedestrian = [S(name="torso", position=(0.0, 0.0, 0.6), rcs_dbsm=-6.0, lobe_width_deg=360.0),
                  S(name="head", position=(0.0, 0.0, 0.93), rcs_dbsm=-15.0, lobe_width_deg=360.0)]
    bicycle = [S(name="wheel", position=(0.6, 0.0, 0.2), facing_deg=90.0, rcs_dbsm=0.0, lobe_width_deg=25.0,
                 mirror=True),
               S(name="rear wheel", position=(-0.6, 0.0, 0.2), facing_deg=90.0, rcs_dbsm=0.0, lobe_width_deg=25.0,
                 mirror=True),
               S(name="frame and pedals", position=(0.0, 0.0, 0.3), rcs_dbsm=-6.0, lobe_width_deg=360.0),
               S(name="rider torso", position=(-0.1, 0.0, 0.7), rcs_dbsm=-6.0, lobe_width_deg=360.0)]
    return {"Sedan": car, "Bus or Truck": truck, "Pedestrian": pedestrian, "Bicycle": bicycle}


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
    # Street layout (benchmarks/gt.md, issue 16): real streets are not a corridor of two flat walls. Building
    # blocks are deep boxes whose fronts step back and forth (their side walls face along the road), side
    # streets open the block rows, traffic signs and street cabinets stand on the sidewalks.
    building_depth_min_m: float = Field(6.0, gt=0)  # depth of a building block away from the road (m)
    building_depth_max_m: float = Field(16.0, gt=0)
    building_setback_max_m: float = Field(4.0, ge=0)  # front of a block behind the building line (m)
    side_street_spacing_m: float = Field(70.0, ge=0)  # mean distance between side streets per side (0 = none)
    side_street_width_m: float = Field(10.0, gt=0)  # mean width of a side street (m)
    sign_spacing_m: float = Field(35.0, ge=0)  # traffic signs per side (0 = none)
    cabinet_spacing_m: float = Field(30.0, ge=0)  # street cabinets / bus-stop walls per side (0 = none)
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


class LidarWeatherPhysicsConfig(StrictModel):
    """Sensor and particle constants of ``lidar.weather_model: measured`` (:mod:`denserradar.synth.lidar_weather`).

    The sensor's are Ouster OS2-like values of the datasheet's order, ASSUMPTIONS (the exact beam of K-Radar's
    OS2-64 is not published in this form); the particles' are the cited optics. Only used when measured.
    """

    wavelength_nm: float = Field(865.0, gt=0)  # OS2 laser (ITU-R P.1814 snow coefficients depend on it)
    visibility_contrast: float = Field(0.02, gt=0, lt=1)  # Koschmieder threshold ε: σ = -ln ε / V = 3.912 / V
    beam_aperture_m: float = Field(0.01, gt=0)  # beam diameter at the exit window (m; assumption)
    beam_divergence_mrad: float = Field(1.6, gt=0)  # full divergence (mrad; OS2 datasheet order 0.09°, assumption)
    overlap_range_m: float = Field(2.0, ge=0)  # biaxial receiver overlap 1 - exp(-(r/r_o)⁴) (m; assumption)
    pulse_half_length_m: float = Field(0.75, gt=0)  # c τ / 2 of a 5 ns pulse (m; assumption)
    # Equivalent Lambertian albedo of one particle in backscatter (a patch of albedo ρ and area A returns ρA/π per
    # sr). Rain: a drop is a transparent sphere; its front-surface specular reflection alone gives R_F / 4 with
    # R_F = ((n-1)/(n+1))² = 0.020 (n = 1.33) -> 0.005; doubled for internal reflections / glory: 0.01
    # (ASSUMPTION of the order). Snow: faceted ice aggregates scatter diffusely; π Q_ext / S with Q_ext = 2 and
    # the lidar ratio of ice clouds S ≈ 25 sr -> 0.25 (ASSUMPTION: cloud-ice value carried to flakes).
    # benchmarks/synth.md ("LiDAR weather") shows how the particle share moves with both.
    rain_particle_albedo: float = Field(0.01, gt=0, le=1)
    snow_particle_albedo: float = Field(0.25, gt=0, le=1)
    # Gunn-Marshall is in melted diameter; a dry flake of density ~0.1 g/cm³ is (1/0.1)^(1/3) ≈ 2.15 x wider
    snow_flake_diameter_factor: float = Field(2.15, ge=1)
    fog_backscatter_per_visibility: float = Field(0.046, gt=0)  # β = 0.046 / V (sr⁻¹ m⁻¹; Rasshofer et al. 2011)
    particle_max_range_m: float = Field(40.0, gt=0)  # particles and fog are looked for up to here (m)
    particle_range_step_m: float = Field(0.05, gt=0)  # integration step of the particle rate (m)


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
    # How weather acts on the LiDAR (issue 24). "legacy" (the default: the published worlds): the per-condition
    # lidar_extinction_per_km / lidar_dropout_probability / lidar_particle_* knobs. "measured": extinction from
    # visibility (Koschmieder) and from the rain / snow rates (ITU-R P.1814), particle returns from the drop /
    # flake size distributions through the beam, a fog volume return, strongest return wins
    # (denserradar.synth.lidar_weather; sources in benchmarks/synth.md, "LiDAR weather").
    weather_model: Literal["legacy", "measured"] = "legacy"
    weather_physics: LidarWeatherPhysicsConfig = Field(default_factory=lambda: LidarWeatherPhysicsConfig())


class PrecipitationConfig(StrictModel):
    """77 GHz precipitation physics (used by :mod:`denserradar.synth.weather`).

    Reflectivity: rain ``Z = a R^b`` (Marshall & Palmer 1948: a = 200, b = 1.6) times a Mie
    correction, since 77 GHz raindrops are not small against λ = 3.9 mm: W-band radars see the
    effective reflectivity saturate 10-15 dB under the Rayleigh value in moderate-heavy rain
    (Lhermitte, "Attenuation and scattering of millimeter wavelength radiation by clouds and
    precipitation", J. Atmos. Oceanic Technol. 1990). Snow: the S-band relation (Gunn & Marshall
    1958, ``Z = 2000 S²``) overstates millimetre-wave returns of large aggregates by ~20 dB, so the
    default is a W-band effective relation ``Ze = 10 S^0.8`` (order of the dry-snow relations of
    W-band cloud radars, e.g. Matrosov, J. Appl. Meteor. Climatol. 2007), with no further correction;
    ``S`` liquid equivalent (mm/h), Z in mm⁶/m³. Volume reflectivity ``η = π⁵ |K_w|² Z / λ⁴``. Attenuation: rain from ITU-R P.838-3 at the
    carrier (k = 1.13, α = 0.718 at 77 GHz, horizontal); dry snow ``γ = c S^d`` (order 1 dB/km per
    mm/h at W band: Nemarich et al., IEEE TGRS 1988, 96 GHz); fog ``γ = K_l · M`` (ITU-R P.840:
    K_l ≈ 3.5 (dB/km)/(g/m³) near 77 GHz, 10 °C).
    """

    carrier_ghz: float = Field(77.0, gt=1, le=1000)
    rain_z_coefficient: float = Field(200.0, gt=0)
    rain_z_exponent: float = Field(1.6, gt=0)
    snow_z_coefficient: float = Field(10.0, gt=0)
    snow_z_exponent: float = Field(0.8, gt=0)
    dielectric_factor: float = Field(0.93, gt=0, le=1)  # |K|² of water
    rain_mie_correction_db: float = -12.0  # effective / Rayleigh reflectivity at 77 GHz (rain)
    snow_mie_correction_db: float = 0.0  # same for snow (the W-band relation is already effective)
    snow_attenuation_coefficient: float = Field(1.0, ge=0)  # c of γ = c S^d (dB/km)
    snow_attenuation_exponent: float = Field(1.0, gt=0)
    fog_attenuation_per_g_m3: float = Field(3.5, ge=0)  # K_l (dB/km per g/m³)
    rain_fall_speed_mps: float = Field(6.0, ge=0)  # mean terminal velocity (Gunn & Kinzer 1949: 2-9 m/s)
    snow_fall_speed_mps: float = Field(1.0, ge=0)  # snowflakes ~0.5-1.5 m/s (Locatelli & Hobbs 1974)
    fall_speed_spread_mps: float = Field(1.5, ge=0)  # spread of particle speeds (size distribution, wind)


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
    # --- receiver: noise is injected per virtual channel, before the angle processing. Typical values of
    # 77 GHz single-chip front ends (TI AWR1843 datasheet: IF high-pass corner 175 kHz-700 kHz, i.e.
    # ~1-3 m at ramp slopes of 30-60 MHz/us; phase noise ~ -95 dBc/Hz at 1 MHz, falling 20 dB/decade);
    # no K-Radar measurement of these exists: they are documented assumptions.
    if_highpass_corner_m: float = Field(1.5, ge=0)  # range of the IF high-pass corner (m; 0: none)
    if_highpass_order: int = Field(1, ge=1)  # poles of the high-pass (20 dB/decade each)
    post_filter_noise_share: float = Field(0.5, ge=0, le=1)  # noise born after the high-pass (flat in range)
    phase_noise_skirt_db: float = 10.0  # leakage phase-noise floor at zero range over the thermal floor (dB)
    phase_noise_skirt_range_m: float = Field(2.0, gt=0)  # where the skirt has fallen 3 dB (then 1/r²)
    noise_angle_gain_exponent: float = Field(0.5, ge=0)  # output gain cos(angle)^-γ (scan-loss compensation)
    # --- residual array errors after calibration (issue 24). Off (0 / None) by default: the ideal array.
    # Model (gain/phase errors and coupling of an automotive array): Schmid, Schuster, Feger & Stelzer, "On the
    # effects of calibration errors and mutual coupling on the beam pattern of an antenna array", IEEE TAP
    # 61(8), 2013. Magnitude: typical residuals after a calibration, ~0.5-1 dB and ~3-5 deg rms, and -25 dB
    # neighbour coupling, are ASSUMPTIONS inside the range quoted by the project brief: no measured figure
    # for K-Radar's sensor was found (uncalibrated 77 GHz PCB arrays: ±1-3 dB, ±10-30 deg). Drawn once per sequence from
    # default_rng([seed, sequence, 0, 1]) (the sensor of the sequence), the same in every frame. The rms is
    # per *virtual channel* g_e[m]·g_a[n]: each axis gets rms/sqrt(2) (dB and deg add in quadrature).
    channel_gain_error_db: float = Field(0.0, ge=0)  # rms gain error per virtual channel (dB; 0 = none)
    channel_phase_error_deg: float = Field(0.0, ge=0)  # rms phase error per virtual channel (deg; 0 = none)
    channel_coupling_db: float | None = None  # nearest-neighbour coupling per axis (dB, random phase; None = none)
    # TDM-MIMO motion phase (issue 24; 0 = off, the default). Transmitters fire one after another within the
    # chirp loop, so a target moving at v adds 4π v T_c / λ per transmit slot across the virtual array; unless
    # compensated it shifts (and, the phase being a staircase, smears) the azimuth of movers: Bechter, Roos &
    # Waldschmidt, "Compensation of motion-induced phase errors in TDM MIMO radars", IEEE MWCL 27(12), 2017.
    # The azimuth elements form `tdm_tx_slots` TX-major blocks (an assumption: K-Radar's array layout is not
    # published in this form). "doppler" compensation removes the phase of the measured (wrapped) speed, so
    # only aliased movers keep a residual (a whole multiple of 2π/N_tx per slot per alias order).
    tdm_tx_slots: int = Field(0, ge=0)
    tdm_compensation: Literal["none", "doppler"] = "none"
    # --- sampling of the scene
    elevation_subgrid_deg: float = Field(0.25, gt=0, le=0.25)  # elevation quantisation (azimuth is exact)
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
    # Clutter fixed in the world (issue 24; off by default: redrawn every frame). Real clutter is a property of
    # the place, not of the frame: small fixed scatterers (drains, debris, kerb stones, stems) return from the
    # same world point frame after frame and decorrelate only as the view changes (Billingsley, Low-Angle
    # Radar Land Clutter, 2002: clutter of fixed scatterers is temporally stable, wind-blown vegetation
    # fluctuates). On:
    # points drawn once per sequence (default_rng([seed, sequence, 0, 2])) on the ground within
    # `clutter_height_max_m`, with the areal density that gives the same mean count in view as
    # `volume_clutter_density_per_m` over the grid's range and azimuth span; each keeps its RCS (exponential,
    # mean volume_clutter_rcs_dbsm) and is static (Doppler from the ego motion). Occlusion is ignored, as before.
    clutter_fixed_in_world: bool = False
    clutter_height_max_m: float = Field(3.0, gt=0)  # fixed clutter points lie 0..this above the ground (m)
    ground_bounce_gain_db: float = -8.0  # mirror ghost below the ground (both legs, dB)
    wall_mirror_gain_db: float = -10.0  # mirror ghost behind large walls (dB)
    # Fresnel wall ghosts (issue 24; off by default: the fixed wall_mirror_gain_db for every ghost). On, the
    # image path's two wall reflections cost |Γ_TE(θ)|⁴ at each scatterer's own incidence angle θ on the wall
    # (smooth half-space, vertical polarisation = TE on a vertical wall), with the relative permittivity of
    # concrete from ITU-R P.2040-1 (Table 3, 1-100 GHz: ε' = 5.24, σ = 0.0462 f_GHz^0.7822 S/m): -16 dB at
    # normal incidence, rising towards grazing, so a ghost is no scaled copy of its target.
    multipath_fresnel: bool = False
    wall_permittivity: float = Field(5.24, gt=1)  # ε' of the walls (ITU-R P.2040-1 concrete)
    wall_conductivity_coefficient: float = Field(0.0462, ge=0)  # σ = c · f_GHz^d (S/m), ITU-R P.2040-1 concrete
    wall_conductivity_exponent: float = 0.7822
    double_bounce_gain_db: float = -25.0  # ego↔target ghost at twice the range (dB)
    ghost_min_snr_db: float = 10.0  # only scatterers this far above noise spawn ghosts (dB)
    max_wall_mirrors: int = Field(4, ge=0)  # largest nearby walls used as mirrors
    precipitation: PrecipitationConfig = Field(default_factory=PrecipitationConfig)
    # --- objects: scattering centres (ScatteringCentreConfig) and the path under vehicle bodies
    scattering_centres: dict[str, list[ScatteringCentreConfig]] = Field(default_factory=_default_centres)
    # Per-class level of the scattering centres and chassis points (issue 24; empty = as configured above, the
    # default). The turntable measurement of the realism report (`turntable_rcs`) puts the default truck at a
    # median 13 dBsm, under the 15-30 dBsm of the radar-physics brief, and the car at 10 dBsm, the low end of
    # the 10-20 dBsm of Kamel et al. (EuCAP 2017) / Matsunami et al. (ICSPCS 2012). configs/fair_world.yaml
    # shifts the centres of those classes so that the median sits near the middle of the measured range
    # (a level calibration of the centres, not new geometry).
    rcs_class_gain_db: dict[str, float] = Field(default_factory=dict)  # label class → dB added to its centres
    # Micro-Doppler of wheels (issue 24; off by default). A wheel rolling without slipping at speed s moves
    # its rim at s(1 + cos α) forward and −s sin α vertically (α from the top): 0 at the contact point, 2s at
    # the top (rigid-body kinematics; Chen, The Micro-Doppler Effect in Radar, Artech House 2011, ch. on
    # rotating parts). On, each wheel-house / wheel centre of a moving object becomes `wheel_rim_points`
    # points on its rim (radius = the centre's hub height, phase = the distance rolled), sharing its RCS.
    micro_doppler_wheels: bool = False
    wheel_rim_points: int = Field(8, ge=2)
    underbody_rcs_dbsm: float = 5.0  # chassis (axles, exhaust, tank) seen via the ground bounce, per point
    underbody_points: int = Field(3, ge=0)  # points along the chassis of cars and trucks
    # --- foliage: tree crowns and hedges are partly transparent at 77 GHz. Weissberger's model
    # (MED, 1982; also ITU-R P.833) gives ~2 dB/m at 77 GHz for a few metres of canopy.
    foliage_loss_db_per_m: float = Field(2.0, ge=0)  # one-way specific attenuation in canopy (dB/m)


class WeatherConditionConfig(StrictModel):
    """How one ``description.txt`` weather condition changes the physics."""

    lidar_extinction_per_km: float = Field(0.0, ge=0)  # one-way, at 865 nm (fog: 3/visibility)
    lidar_dropout_probability: float = Field(0.0, ge=0, le=1)  # extra missing returns
    lidar_particle_probability: float = Field(0.0, ge=0, le=1)  # spurious near return per ray
    lidar_particle_mean_range_m: float = Field(4.0, gt=0)  # mean range of particle returns (m)
    # radar: precipitation as a beam-filling volume (see denserradar.synth.weather)
    rain_rate_mm_per_h: float = Field(0.0, ge=0)  # rain rate R (Z = 200 R^1.6; ITU-R P.838 attenuation)
    snow_rate_mm_per_h: float = Field(0.0, ge=0)  # liquid-equivalent snowfall S (W-band Ze = 10 S^0.8)
    fog_liquid_water_g_per_m3: float = Field(0.0, ge=0)  # cloud/fog liquid water (ITU-R P.840 attenuation)
    radome_loss_db: float = Field(0.0, ge=0)  # two-way loss of a wet / iced radome (dB)
    ground_radar_factor: float = Field(1.0, ge=0)  # wet roads scatter less diffusely
    ground_lidar_factor: float = Field(1.0, ge=0)  # wet roads return less LiDAR light
    # lidar.weather_model "measured" only (the legacy model ignores these): the meteorological visibility of the
    # fog / haze (m; None = from fog_liquid_water_g_per_m3 by Kunkel 1984, no fog = none), and whether the
    # snow is wet (ITU-R P.1814 wet-snow law; dry otherwise). Rain and snow rates are the radar's above.
    visibility_m: float | None = Field(None, gt=0)
    snow_wet: bool = False


def _default_weather() -> dict[str, WeatherConditionConfig]:
    """Conditions of K-Radar's ``description.txt``. Radar values: rain rates of moderate / heavy
    rain (AMS glossary: moderate 2.5-7.6 mm/h, heavy > 7.6 mm/h); heavy snow ≥ 2.5 mm/h liquid
    equivalent; fog with 0.05-0.1 g/m³ (visibility ~150 m); wet-radome two-way losses of a few dB
    as measured for water films at 77 GHz (Arage et al., "Effects of water and ice layer on
    automotive radar", German Microwave Conf. 2006; Hasirlioglu et al., ITSC 2016)."""
    W = WeatherConditionConfig
    return {
        "normal": W(),
        # lidar.weather_model "measured": overcast haze with 20 km visibility (the "very good" class of the
        # international visibility code, 20-50 km: σ = 3.912 / 20 km = 0.20 /km); fog's visibility follows from
        # its 0.1 g/m³ by Kunkel (1984): 205 m; rain and snow extinction from the rates (ITU-R P.1814); sleet's
        # snow is wet
        "overcast": W(lidar_extinction_per_km=0.1, visibility_m=20000.0),
        # visibility ~150 m: α = 3 / V ≈ 20 /km; radar barely affected
        "fog": W(lidar_extinction_per_km=20.0, lidar_dropout_probability=0.02,
                 lidar_particle_probability=0.01, lidar_particle_mean_range_m=6.0,
                 fog_liquid_water_g_per_m3=0.1, radome_loss_db=0.5),
        "rain": W(lidar_extinction_per_km=2.0, lidar_dropout_probability=0.03,
                  lidar_particle_probability=0.005, lidar_particle_mean_range_m=3.0,
                  rain_rate_mm_per_h=10.0, radome_loss_db=3.0, ground_radar_factor=0.6, ground_lidar_factor=0.5),
        "sleet": W(lidar_extinction_per_km=4.0, lidar_dropout_probability=0.05,
                   lidar_particle_probability=0.01, lidar_particle_mean_range_m=3.0,
                   rain_rate_mm_per_h=5.0, snow_rate_mm_per_h=1.5, snow_wet=True, radome_loss_db=4.0,
                   ground_radar_factor=0.6, ground_lidar_factor=0.5),
        "lightsnow": W(lidar_extinction_per_km=3.0, lidar_dropout_probability=0.03,
                       lidar_particle_probability=0.015, lidar_particle_mean_range_m=4.0,
                       snow_rate_mm_per_h=0.8, radome_loss_db=1.0,
                       ground_radar_factor=0.8, ground_lidar_factor=0.8),
        "heavysnow": W(lidar_extinction_per_km=12.0, lidar_dropout_probability=0.08,
                       lidar_particle_probability=0.05, lidar_particle_mean_range_m=5.0,
                       snow_rate_mm_per_h=3.0, radome_loss_db=2.0,
                       ground_radar_factor=0.7, ground_lidar_factor=0.7),
    }


class SynthConfig(StrictModel):
    # radar grid + LiDAR resolution preset (RadarGrid.preset): mini 16x128x16x48 (LiDAR columns_mini);
    # kradar 64x256x37x107; kradar-angles 16x64x37x107, K-Radar's 1 deg angles with range and Doppler cut
    # for CPU training (both LiDAR columns_kradar)
    preset: Literal["mini", "kradar", "kradar-angles"] = "mini"
    sequences: int = Field(2, ge=1)
    frames: int = Field(40, ge=1)  # labelled frames per sequence (10 Hz)
    seed: int = 0
    # one of WEATHER_CONDITIONS, "mixed" (drawn per sequence) / "cycle" (WEATHER_MODES), or a comma-separated
    # list of conditions, one per sequence in turn ("normal,rain,heavysnow")
    weather: str = "normal"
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

    def check_weather(self, weather: str | None = None) -> None:
        """Raise ValueError naming the entry unless ``weather`` (default ``self.weather``) is a condition of
        ``weather_conditions``, a mode of :data:`WEATHER_MODES` or a comma-separated list of conditions."""
        weather = self.weather if weather is None else weather
        if weather in WEATHER_MODES:
            return
        for name in weather_list(weather) or (weather,):
            if name not in self.weather_conditions:
                raise ValueError(f"unknown weather {name!r} in {weather!r}; choose one of "
                                 f"{sorted(self.weather_conditions)}, {' or '.join(WEATHER_MODES)}, or a "
                                 "comma-separated list of conditions (sequence i takes entry i)")


# Radar keys added by issue 24 (the "fair world" effects). At their default (off) values the world is
# bit-identical to the one before them, so the dataset fingerprint leaves them out: datasets written before
# keep their hash and resume (`world_hash_fields`).
FAIR_WORLD_KEYS = ("channel_gain_error_db", "channel_phase_error_deg", "channel_coupling_db", "clutter_fixed_in_world",
                   "clutter_height_max_m", "multipath_fresnel", "wall_permittivity", "wall_conductivity_coefficient",
                   "wall_conductivity_exponent", "rcs_class_gain_db", "micro_doppler_wheels", "wheel_rim_points",
                   "tdm_tx_slots", "tdm_compensation")


# LiDAR-weather keys added by issue 24: with `lidar.weather_model: legacy` (the default) none of them acts, so
# the fingerprint leaves them all out (the per-condition ones included) and legacy datasets keep their hash.
LIDAR_WEATHER_KEYS = ("weather_model", "weather_physics")
LIDAR_WEATHER_CONDITION_KEYS = ("visibility_m", "snow_wet")


def world_hash_fields(cfg_dict: dict) -> dict:
    """``cfg_dict`` (a ``SynthConfig`` dumped as JSON) without the :data:`FAIR_WORLD_KEYS` that hold their defaults,
    and without the LiDAR-weather keys while ``lidar.weather_model`` is ``"legacy"``."""
    out = without_defaults(cfg_dict, {"radar": RadarConfig().model_dump(mode="json")},
                           [f"radar.{k}" for k in FAIR_WORLD_KEYS])
    out["radar"] = dict(out.get("radar", {}))
    lidar = dict(out.get("lidar", {}))
    if lidar.get("weather_model", "legacy") == "legacy":
        for k in LIDAR_WEATHER_KEYS:
            lidar.pop(k, None)
        if "weather_conditions" in out:
            out["weather_conditions"] = {name: {k: v for k, v in w.items() if k not in LIDAR_WEATHER_CONDITION_KEYS}
                                         for name, w in out["weather_conditions"].items()}
    if "lidar" in out:
        out["lidar"] = lidar
    return out
