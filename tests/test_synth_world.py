"""The radar world's physics: scattering centres, the floor bounce, foliage, volume weather."""

from dataclasses import dataclass

import numpy as np
import pytest
import torch

from denserradar.geometry.se3 import Calibration
from denserradar.synth.config import SynthConfig, WeatherConditionConfig
from denserradar.synth.foliage import box_chords, cylinder_chords
from denserradar.synth.radar import highpass_gain
from denserradar.synth.scene import (
    VEGETATION,
    Ground,
    Primitives,
    Road,
    Scene,
    SceneObject,
    _vehicle_parts,
    centre_positions,
    centre_rcs,
)
from denserradar.synth.sequence import KIND_CENTRE, KIND_SURFACE, KIND_UNDERBODY, SequenceSimulator
from denserradar.synth.weather import (
    p838_coefficients,
    path_loss_db,
    specific_attenuation_db_per_km,
    volume_reflectivity,
)

torch.set_num_threads(1)
CALIB = Calibration(frame_diff=2, dx=-2.5, dy=0.0, z_offset=0.7)  # radar at x = 2.5 m, z = 1.2 m (world)


@dataclass
class TurnedObject(SceneObject):
    """A standing object at a fixed world position and yaw (for aspect sweeps)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def pose2d(self, road, t):
        return self.x, self.y, self.yaw


def open_scene(objects, static=None, ground_z=0.0):
    """A straight road along +x, the ego standing at the origin (LiDAR 1.9 m above z = 0); ``ground_z`` far
    below takes the ground out of view (objects stand on the ground: only for empty scenes)."""
    s = np.arange(-100.0, 300.0, 0.5)
    road = Road(s, s.copy(), np.zeros_like(s), np.zeros_like(s))
    return Scene(road, Ground(ground_z, 0.0, 0.0), static if static is not None else Primitives.empty(), objects,
                 np.zeros(2), np.array([-1.0, 100.0]), 0.0, 1.9 - ground_z if ground_z else 1.9)


def config():
    cfg = SynthConfig(preset="mini", frames=2, sequences=1)
    cfg.radar.volume_clutter_density_per_m = 0.0
    cfg.materials["asphalt"].radar_diffuse = 0.0  # a black ground: surface scatterers are the objects'
    return cfg


def car(yaw=0.0, x=22.5, y=0.0):
    return TurnedObject(1, "Sedan", (4.5, 1.8, 1.5), _vehicle_parts(4.5, 1.8, 1.5, False), 0.0, 0.0, 0.0, 1,
                        x=x, y=y, yaw=yaw)


def scatterers_of(sim, t=0.0, seed=0):
    T = sim.scene.lidar_pose(t)
    return sim.radar_scatterers(T, sim.scene.primitives_at(t), t, np.random.default_rng(seed))


def rcs_of(sim, sc, mask):
    """Σ σ (m²) of the selected scatterers, undoing K / R⁴ and the receiver's high-pass."""
    rc = sim.cfg.radar
    r = sc.range_m[mask]
    return float((sc.power[mask] * r ** 4 / sim.radar_k /
                  highpass_gain(r, rc.if_highpass_corner_m, rc.if_highpass_order)).sum())


# ------------------------------------------------------------------------------ scattering centres
def test_centre_rcs_hand_values():
    face, rcs, width = np.array([0.0, 90.0, 0.0]), np.array([10.0, 0.0, -6.0]), np.array([30.0, 60.0, 360.0])
    s = centre_rcs(np.array([0.0, 0.0, 0.0]), face, rcs, width)
    np.testing.assert_allclose(s, [10.0, np.exp(-(90 / 60) ** 2) * 0.0, 10 ** -0.6], atol=1e-12)
    assert centre_rcs(np.array([30.0]), face[:1], rcs[:1], width[:1])[0] == pytest.approx(10 * np.exp(-1))
    assert centre_rcs(np.array([120.0]), face[:1], rcs[:1], width[:1])[0] == 0.0  # behind the centre
    assert centre_rcs(np.array([-330.0]), face[:1], rcs[:1], width[:1])[0] == pytest.approx(10 * np.exp(-1))


def test_rotating_car_rcs_follows_its_pattern():
    """A car turned through 360° in free space: the summed RCS of its centres follows the configured pattern."""
    cfg = config()
    centres = cfg.radar.scattering_centres["Sedan"]
    p_loc, face, rcs, width = centre_positions((4.5, 1.8, 1.5), centres)
    radar_xy = np.array([2.5, 0.0])
    got, want = [], []
    for yaw_deg in range(0, 360, 15):
        yaw = np.deg2rad(yaw_deg)
        sim = SequenceSimulator(cfg, scene=open_scene([car(yaw)]), calibration=CALIB)
        sc, _ = scatterers_of(sim)
        got.append(rcs_of(sim, sc, sc.kind == KIND_CENTRE))
        # pattern: every centre's lobe at its own aspect (object frame direction to the radar)
        c, s = np.cos(yaw), np.sin(yaw)
        world = np.array([22.5, 0.0]) + p_loc[:, :2] @ np.array([[c, s], [-s, c]])
        d = radar_xy - world
        aspect = np.degrees(np.arctan2(-s * d[:, 0] + c * d[:, 1], c * d[:, 0] + s * d[:, 1]))
        want.append(centre_rcs(aspect, face, rcs, width).sum())
    got_db, want_db = 10 * np.log10(np.array(got)), 10 * np.log10(np.array(want))
    # front / rear ~10 dBsm, broadside weaker except wheel houses: the pattern is strongly aspect dependent
    assert want_db.max() - want_db.min() > 4.0
    np.testing.assert_allclose(got_db, want_db, atol=0.5)


def body(sc):
    """Surface scatterers (the ground is black in :func:`config`: the car's panels)."""
    return sc.kind == KIND_SURFACE


def test_vehicle_panels_are_dark_except_near_normal_incidence():
    cfg = config()
    sim = SequenceSimulator(cfg, scene=open_scene([car(np.deg2rad(30.0))]), calibration=CALIB)
    sc, _ = scatterers_of(sim)
    panels = rcs_of(sim, sc, body(sc))
    centres = rcs_of(sim, sc, sc.kind == KIND_CENTRE)
    assert 10 * np.log10(panels) < -3.0  # oblique: no flash, panels nearly dark (metal σ⁰ = 2 would be ~+10 dBsm)
    assert 10 * np.log10(centres) > 0.0  # the centres carry the return
    square = SequenceSimulator(cfg, scene=open_scene([car(0.0)]), calibration=CALIB)
    sc0, _ = scatterers_of(square)
    assert 10 * np.log10(rcs_of(square, sc0, body(sc0))) > 5.0  # rear panel flash


def test_floor_bounce_shows_the_chassis_below_the_ground():
    cfg = config()
    sim = SequenceSimulator(cfg, scene=open_scene([car(0.0)]), calibration=CALIB)
    sc, _ = scatterers_of(sim)
    under = sc.select(sc.kind == KIND_UNDERBODY)
    assert len(under) == cfg.radar.underbody_points
    # the chassis 0.3 m high seen through the ground: image at z = −0.3 m, radar at 1.2 m
    z = under.range_m * np.sin(np.deg2rad(under.elevation_deg)) + 1.2
    np.testing.assert_allclose(z, -0.3, atol=0.05)
    x = 22.5 + 0.7 * 4.5 * ((np.arange(3) + 0.5) / 3 - 0.5) - 2.5
    np.testing.assert_allclose(np.sort(under.range_m), np.sort(np.hypot(x, 1.5)), atol=1e-6)
    gain_db = 10 * np.log10(rcs_of(sim, sc, sc.kind == KIND_UNDERBODY) / 3)
    assert gain_db == pytest.approx(cfg.radar.underbody_rcs_dbsm + cfg.radar.ground_bounce_gain_db, abs=0.1)
    # a box on the ground in front of the car blocks the bounce point: no floor bounce
    block = Primitives(np.array([[16.0, 0.0, 0.25]]), np.array([[1.0, 6.0, 0.5]]), np.zeros(1), np.array([1]),
                       np.array([-1]), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, np.int64),
                       np.zeros(0, np.int64))
    blocked = SequenceSimulator(cfg, scene=open_scene([car(0.0)], static=block), calibration=CALIB)
    sc_b, _ = scatterers_of(blocked)
    assert (sc_b.kind == KIND_UNDERBODY).sum() == 0


# ------------------------------------------------------------------------------ foliage
def test_chord_lengths_hand_cases():
    o = np.zeros(3)
    d = np.array([[1.0, 0.0, 0.0], [np.cos(0.3), np.sin(0.3), 0.0], [0.0, 1.0, 0.0]])
    ch = box_chords(np.array([10.0, 0.0, 0.0]), np.array([2.0, 10.0, 4.0]), 0.0, o, d, np.full(3, 100.0))
    np.testing.assert_allclose(ch, [2.0, 2.0 / np.cos(0.3), 0.0])
    # cut at t_max inside the box
    assert box_chords(np.array([10.0, 0, 0]), np.array([2.0, 10, 4]), 0.0, o, d[:1], np.array([9.5]))[0] == 0.5
    cy = cylinder_chords(np.array([10.0, 0.0, -1.0]), 2.0, 3.0, o, d[:1], np.array([100.0]))
    assert cy[0] == pytest.approx(4.0)
    off = cylinder_chords(np.array([10.0, 1.0, -1.0]), 2.0, 3.0, o, d[:1], np.array([100.0]))
    assert off[0] == pytest.approx(2 * np.sqrt(3.0))


def test_radar_sees_through_a_hedge_with_its_loss_per_metre():
    cfg = config()
    thickness = 1.2
    hedge = Primitives(np.array([[15.0, 0.0, 1.0]]), np.array([[thickness, 12.0, 2.0]]), np.zeros(1),
                       np.array([VEGETATION]), np.array([-1]), np.zeros((0, 3)), np.zeros(0), np.zeros(0),
                       np.zeros(0, np.int64), np.zeros(0, np.int64))
    clear = SequenceSimulator(cfg, scene=open_scene([car(0.0)]), calibration=CALIB)
    hedged = SequenceSimulator(cfg, scene=open_scene([car(0.0)], static=hedge), calibration=CALIB)
    sc0, _ = scatterers_of(clear)
    sc1, surf1 = scatterers_of(hedged)
    for sel in (lambda sc: sc.kind == KIND_CENTRE, body):
        behind0 = sel(sc0) & (sc0.range_m > 17.0)
        behind1 = sel(sc1) & (sc1.range_m > 17.0)
        ratio_db = 10 * np.log10(sc1.power[behind1].sum() / sc0.power[behind0].sum())
        # near-normal rays: the chord is the hedge thickness (within 1 % at these angles)
        assert ratio_db == pytest.approx(-2 * cfg.radar.foliage_loss_db_per_m * thickness, abs=0.3)
    # the radar-visible truth includes the car behind the thin hedge; the LiDAR stops at the leaves
    assert (surf1[:, 0] > 17.0).sum() > 10
    f = hedged.simulate_frame(0)
    xyz = f.lidar.xyz
    ahead = (np.abs(xyz[:, 1]) < 1.0) & (np.linalg.norm(xyz, axis=1) > 1.0)
    assert ahead.sum() > 10 and np.all(xyz[ahead, 0] < 15.0 + 2.5 - thickness / 2 + 0.3)


# ------------------------------------------------------------------------------ weather
def test_p838_coefficients_match_the_recommendation():
    # ITU-R P.838-3 values tabulated from its own formula (horizontal): 10 GHz and 30 GHz
    k10, a10 = p838_coefficients(10.0)
    assert k10 == pytest.approx(0.01217, rel=0.01) and a10 == pytest.approx(1.2571, rel=0.01)
    k30, a30 = p838_coefficients(30.0)
    assert k30 == pytest.approx(0.2403, rel=0.01) and a30 == pytest.approx(0.9485, rel=0.01)
    # at 77 GHz heavy rain (25 mm/h) costs ~10 dB/km one way (radar-physics brief)
    w = WeatherConditionConfig(rain_rate_mm_per_h=25.0)
    assert specific_attenuation_db_per_km(w, SynthConfig().radar.precipitation) == pytest.approx(11.4, abs=0.3)
    with pytest.raises(ValueError):
        p838_coefficients(0.5)


def test_rain_attenuates_a_target_at_the_known_rate():
    cfg = config()
    cfg.weather_conditions["rain"].radome_loss_db = 1.5
    phys = cfg.radar.precipitation
    gamma = specific_attenuation_db_per_km(cfg.weather_for("rain"), phys)
    for x in (12.5, 42.5):
        dry = SequenceSimulator(cfg, scene=open_scene([car(0.0, x=x)]), calibration=CALIB)
        wet = SequenceSimulator(cfg, scene=open_scene([car(0.0, x=x)]), calibration=CALIB, weather="rain")
        sd, _ = scatterers_of(dry)
        sw, _ = scatterers_of(wet)
        ratio_db = 10 * np.log10(sd.power[sd.kind == KIND_CENTRE].sum() / sw.power[sw.kind == KIND_CENTRE].sum())
        r = x - 2.5 - 2.25
        assert ratio_db == pytest.approx(2 * gamma * r / 1000 + 1.5, abs=0.02)
    np.testing.assert_allclose(path_loss_db(np.array([0.0, 1000.0]), cfg.weather_for("rain"), phys),
                               [1.5, 2 * gamma + 1.5])


def test_reflectivity_hand_value():
    phys = SynthConfig().radar.precipitation
    w = WeatherConditionConfig(rain_rate_mm_per_h=10.0)
    z = 200 * 10 ** 1.6  # Marshall-Palmer: 39.0 dBZ
    assert 10 * np.log10(z) == pytest.approx(39.0, abs=0.05)
    lam = 299_792_458.0 / 77e9
    eta = np.pi ** 5 * 0.93 * z * 1e-18 / lam ** 4 * 10 ** (phys.rain_mie_correction_db / 10)
    assert volume_reflectivity(w, phys) == pytest.approx(eta, rel=1e-9)
    assert volume_reflectivity(WeatherConditionConfig(), phys) == 0.0


def test_volume_clutter_falls_as_range_squared():
    """Empty world, a cloudburst (50 mm/h) without radome loss: the excess power over the dry cube ∝ r⁻²."""
    cfg = config()
    cfg.radar.if_highpass_corner_m = 0.0
    cfg.radar.phase_noise_skirt_db = -200.0
    cfg.radar.leakage_power_db = -100.0
    w = cfg.weather_conditions["rain"]
    w.rain_rate_mm_per_h, w.radome_loss_db, w.ground_radar_factor = 50.0, 0.0, 1.0
    scene = open_scene([], ground_z=-500.0)
    dry = SequenceSimulator(cfg, scene=scene, calibration=CALIB).simulate_frame(0)
    wet = SequenceSimulator(cfg, scene=scene, calibration=CALIB, weather="rain").simulate_frame(0)
    g = dry.radar.grid
    excess = wet.radar.power.astype(np.float64).mean(axis=(0, 2, 3)) - dry.radar.power.astype(np.float64).mean(
        axis=(0, 2, 3))
    sel = (g.range_m > 2.0) & (g.range_m < 12.0)
    # undo the two-way path attenuation (0.5 dB over these 10 m), then fit the power law
    att = 10 ** (path_loss_db(g.range_m[sel], w, cfg.radar.precipitation) / 10)
    slope = np.polyfit(np.log(g.range_m[sel]), np.log(np.maximum(excess[sel] * att, 1e-30)), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.25)
    # the volume return is over the noise at a few metres, far under it beyond 30 m
    n0 = cfg.radar.noise_power
    assert excess[int(round(g.range_index(3.0)))] > n0
    assert excess[g.range_m > 30].mean() < 0.3 * n0


def test_render_of_scattering_centres_matches_the_naive_sum():
    """The naive 4-deep reference of the renderer, on a real frame's scattering centres and floor bounce."""
    from test_synth_radar import naive_render  # tests/ is on sys.path (pytest's rootdir conftest)

    from denserradar.synth.radar import render_power

    cfg = config()
    sim = SequenceSimulator(cfg, scene=open_scene([car(np.deg2rad(200.0)), car(np.deg2rad(75.0), x=14.0, y=4.0)]),
                            calibration=CALIB)
    sc, _ = scatterers_of(sim)
    sc = sc.select(np.isin(sc.kind, (KIND_CENTRE, KIND_UNDERBODY)))
    assert len(sc) >= 8 and (sc.kind == KIND_UNDERBODY).any()
    phases = np.random.default_rng(1).uniform(0, 2 * np.pi, len(sc))
    got = render_power(sc, sim.grid, sim.response, noise_power=0.0, rng=np.random.default_rng(0),
                       range_half_width_bins=sim.grid.shape[1], range_chunk_bins=16, phases=phases)
    ref = naive_render(sc, sim.grid, sim.response, phases)
    np.testing.assert_allclose(got, ref, rtol=2e-3, atol=2e-4 * ref.max())
