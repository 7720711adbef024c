"""LiDAR weather of ``lidar.weather_model: measured`` (denserradar.synth.lidar_weather): hand-computed cases, naive
references, statistical and analytic properties; the legacy default world unchanged."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from denserradar.synth import lidar_weather as lw
from denserradar.synth.config import SynthConfig, world_hash_fields
from denserradar.synth.lidar import lidar_extinction_per_m

BEAM = {"aperture_m": 0.01, "divergence_rad": 1.6e-3, "overlap_range_m": 2.0}


# ------------------------------------------------------------------ hand-computed tiny cases
def test_koschmieder_and_itu_power_laws_by_hand():
    # 3.912 / 3912 m = 1e-3 /m
    assert lw.koschmieder_extinction_per_m(-math.log(0.02) * 1000.0) == pytest.approx(1e-3, rel=1e-12)
    assert lw.koschmieder_extinction_per_m(1000.0, contrast=0.05) == pytest.approx(2.9957e-3, rel=1e-4)
    # ITU-R P.1814 rain at 10 mm/h: 1.076 · 10^0.67 = 5.0327 dB/km = 1.1588 /km (÷ 4.3429)
    assert lw.power_law_extinction_per_m(10.0, *lw.RAIN_P1814) == pytest.approx(5.0327 / 4.3429 / 1000, rel=1e-4)
    assert lw.power_law_extinction_per_m(0.0, *lw.RAIN_P1814) == 0.0
    # dry snow at 865 nm: k = 5.42e-5 · 865 + 5.4958776 = 5.5428 dB/km, α = 1.38
    k, a = lw.snow_p1814_coefficients(865.0, wet=False)
    assert (k, a) == (pytest.approx(5.5428, abs=1e-4), 1.38)
    # Kunkel: 0.1 g/m³ -> 144.7 · 0.1^0.88 = 19.08 /km -> V = 3.912 / 19.08 km = 205 m
    assert lw.fog_visibility_m(0.1) == pytest.approx(205.0, abs=0.5)
    assert lw.fog_visibility_m(0.0) == math.inf
    # Marshall-Palmer at 1 mm/h: N0 = 8000, Λ = 4.1
    assert lw.size_distribution("rain", 1.0) == (8000.0, 4.1)


def test_max_detection_range_by_hand_and_two_way_transmission():
    # clear air: r = sqrt(ρ / thr) = sqrt(0.2 / 5e-6) = 200 m exactly
    assert lw.max_detection_range_m(0.2, 0.0, 5e-6) == pytest.approx(200.0, rel=1e-12)
    r = lw.max_detection_range_m(0.2, 0.01, 5e-6)
    assert 0.2 * math.exp(-0.02 * r) / r ** 2 == pytest.approx(5e-6, rel=1e-9)
    assert lw.two_way_transmission(50.0, 0.01) == pytest.approx(math.exp(-1.0))


def test_bad_inputs_raise_one_clear_error():
    with pytest.raises(ValueError, match="visibility must be > 0"):
        lw.koschmieder_extinction_per_m(0.0)
    with pytest.raises(ValueError, match="species must be one of"):
        lw.size_distribution("hail", 1.0)
    with pytest.raises(ValueError, match="rate must be >= 0"):
        lw.power_law_extinction_per_m(-1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="increasing"):
        lw.first_particle(np.random.default_rng(0), 3, np.array([1.0, 1.0]), np.array([0.1, 0.1]))


# ------------------------------------------------------------------ naive references
def test_particle_rate_matches_a_brute_force_integral_over_sizes():
    n0, slope = lw.size_distribution("snow", 3.0)
    kw = dict(albedo=0.25, extinction_per_m=0.005, threshold=5e-6, **BEAM)
    for r in (1.5, 3.0, 7.0, 20.0):
        fast = lw.particle_rate_per_m(np.array([r]), n0_per_m3_mm=n0, slope_per_mm=slope, diameter_factor=2.15, **kw)[0]
        # naive: count particles of every size (melted D, mm) whose return reaches the threshold
        d = np.linspace(0, 30, 300001)
        w = BEAM["aperture_m"] + BEAM["divergence_rad"] * r
        fill = np.minimum(1.0, (2.15 * d * 1e-3 / w) ** 2)
        o = 1 - math.exp(-(r / BEAM["overlap_range_m"]) ** 4)
        s = kw["albedo"] * o * fill * math.exp(-2 * kw["extinction_per_m"] * r) / r ** 2
        dens = np.trapezoid(n0 * np.exp(-slope * d) * (s >= kw["threshold"]), d)
        assert fast == pytest.approx(math.pi / 4 * w ** 2 * dens, rel=2e-3, abs=1e-9)


# ------------------------------------------------------------------ statistical / analytic properties
def test_first_particle_survival_is_exp_minus_integrated_rate():
    rng = np.random.default_rng(1)
    grid = np.linspace(0.8, 40.0, 785)
    rate = 0.05 * np.exp(-grid / 10.0)
    r = lw.first_particle(rng, 200_000, grid, rate)
    for r0 in (2.0, 5.0, 15.0, 39.0):
        m = grid <= r0
        expected = math.exp(-np.trapezoid(rate[m], grid[m]) - rate[m][-1] * (r0 - grid[m][-1]))
        p = np.mean(r > r0)
        assert abs(p - expected) < 4.5 * math.sqrt(expected * (1 - expected) / len(r))


def test_beer_lambert_survival_of_returns_over_many_rays():
    # Returns of a wall at range r with per-ray albedo uniform in [0, 1]: a return survives when
    # ρ e^(−2σr)/r² ≥ thr, so P(survive) = 1 − thr r² e^(2σr) — the two-way Beer–Lambert law, binomial tolerance.
    rng = np.random.default_rng(2)
    thr, sigma = 5e-6, 0.012
    for r in (20.0, 40.0, 60.0):
        rho = rng.random(100_000)
        alive = rho * lw.two_way_transmission(r, sigma) / r ** 2 >= thr
        p = 1 - thr * r ** 2 * math.exp(2 * sigma * r)
        assert abs(alive.mean() - p) < 4.5 * math.sqrt(p * (1 - p) / len(rho))


def test_max_range_shrinks_monotonically_with_extinction():
    sig = [0.0, 1e-4, 1e-3, 5e-3, 2e-2, 8e-2]
    ranges = [lw.max_detection_range_m(0.12, s, 5e-6) for s in sig]
    assert all(a > b for a, b in zip(ranges, ranges[1:]))


def test_condition_extinctions_follow_the_cited_laws():
    cfg = SynthConfig()
    phys = cfg.lidar.weather_physics
    ext = {w: lidar_extinction_per_m(cfg.weather_for(w), phys) for w in cfg.weather_conditions}
    assert ext["normal"] == 0.0
    assert ext["overcast"] == pytest.approx(3.912 / 20000, rel=1e-3)
    assert ext["fog"] == pytest.approx(3.912 / 205.0, rel=5e-3)
    assert ext["heavysnow"] > ext["lightsnow"] > 0
    assert ext["fog"] > ext["heavysnow"] > ext["rain"]


# ------------------------------------------------------------------ the simulator
def _scan_stats(cfg, weather):
    from denserradar.synth.sequence import SequenceSimulator

    f = SequenceSimulator(cfg, weather=weather).simulate_frame(0)
    r = np.linalg.norm(f.lidar.xyz, axis=1)
    part = np.zeros(len(r), bool)
    part[f.lidar_particles] = True
    keep = r > 0
    return {"surface": int((keep & ~part).sum()), "particles": int(part.sum()),
            "p95": float(np.percentile(r[keep & ~part], 95)), "part_r": r[part], "intensity": f.lidar.points[:, 3]}


def test_measured_weather_loses_far_points_and_adds_near_particles():
    cfg = SynthConfig(preset="mini", frames=1, seed=5)
    cfg.lidar.weather_model = "measured"
    clear, fog, snow = (_scan_stats(cfg, w) for w in ("normal", "fog", "heavysnow"))
    assert clear["particles"] == 0
    for s in (fog, snow):
        assert s["surface"] < clear["surface"] and s["p95"] < clear["p95"] and s["particles"] > 0
    assert fog["p95"] < snow["p95"]  # fog (σ 19 /km) shortens the range more than heavy snow (5.8 /km)
    assert np.median(snow["part_r"]) < 15.0  # particles near the sensor


def test_measured_weather_is_reproducible_and_the_legacy_default_unchanged():
    cfg = SynthConfig(preset="mini", frames=1, seed=5)
    cfg.lidar.weather_model = "measured"
    a, b = _scan_stats(cfg, "rain"), _scan_stats(cfg, "rain")
    assert a["surface"] == b["surface"] and np.array_equal(a["part_r"], b["part_r"])
    # the default (legacy) model's fingerprint ignores every new key, so legacy datasets keep their hash
    legacy = json.loads(SynthConfig().model_dump_json())
    stripped = world_hash_fields(legacy)
    assert "weather_model" not in stripped["lidar"] and "weather_physics" not in stripped["lidar"]
    assert all("visibility_m" not in w and "snow_wet" not in w for w in stripped["weather_conditions"].values())
    measured = world_hash_fields(json.loads(cfg.model_dump_json()))
    assert measured["lidar"]["weather_model"] == "measured"
    assert measured["weather_conditions"]["overcast"]["visibility_m"] == 20000.0


def test_mixed_weather_covers_the_seven_conditions_reproducibly():
    from denserradar.synth.config import WEATHER_CONDITIONS
    from denserradar.synth.sequence import SequenceSimulator

    cfg = SynthConfig(preset="mini", frames=1, seed=0, weather="mixed")
    drawn = [SequenceSimulator(cfg, sequence_index=i).weather_name for i in range(40)]
    again = [SequenceSimulator(cfg, sequence_index=i).weather_name for i in range(40)]
    assert drawn == again
    assert set(drawn) == set(WEATHER_CONDITIONS)


def test_a_weather_list_gives_each_sequence_its_entry_on_the_single_weather_worlds_streets():
    """synth.weather "normal,rain,heavysnow": sequence i takes entry i mod 3 (the demo's weather mix), its streets
    are those of the same seed in one weather, and a misspelt entry is refused naming it (CLI and experiment)."""
    from denserradar.config import ConfigError
    from denserradar.pipeline.config import load_experiment_config
    from denserradar.synth.sequence import SequenceSimulator

    listed = SynthConfig(preset="mini", frames=1, seed=3, weather="normal,rain,heavysnow")
    names = [SequenceSimulator(listed, sequence_index=i).weather_name for i in range(4)]
    assert names == ["normal", "rain", "heavysnow", "normal"]
    single = SynthConfig(preset="mini", frames=1, seed=3, weather="rain")
    a, b = SequenceSimulator(listed, sequence_index=1), SequenceSimulator(single, sequence_index=1)
    assert a.weather == b.weather and np.array_equal(a.ego_poses()[1], b.ego_poses()[1])
    with pytest.raises(ValueError, match="'snowy' in 'normal,snowy'"):
        SynthConfig(weather="normal,snowy").check_weather()
    with pytest.raises(ConfigError, match="test world 'w'.*'snowy'"):
        load_experiment_config(overrides={"experiment": {"test_worlds": {
            "w": {"label": "W", "synth": {"seed": 9, "weather": "normal,snowy"}}}}})


# ------------------------------------------------------------------ the realism report's statistic
def _frame(ranges, intensity, particle):
    pts = np.zeros((len(ranges) + 1, 9), np.float32)  # + one no-return row (all zero), left out
    pts[:-1, 0] = ranges
    pts[:-1, 3] = intensity
    return {"lidar_points": pts, "lidar_particle": np.array(list(particle) + [False])}


def test_realism_lidar_weather_statistic_by_hand():
    from denserradar.synth.realism import lidar_weather

    clear = [_frame([10.0, 20.0, 30.0, 40.0], [100.0, 10.0, 1.0, 0.5], [False] * 4)]
    wet = [_frame([10.0, 20.0, 2.0, 3.0], [90.0, 8.0, 5.0, 5.0], [False, False, True, True])]
    s = lidar_weather(clear, wet, extinction_per_m=0.01, threshold_counts=0.2)
    assert s["lost"] == 0.5 and s["particle_share"] == 0.5 and s["particle_median_m"] == 2.5
    # Beer-Lambert on the clear returns: 1·e^(-0.6) = 0.55 ≥ 0.2 survives, 0.5·e^(-0.8) = 0.22 ≥ 0.2 survives
    assert s["lost_extinction_expected"] == 0.0
    s2 = lidar_weather(clear, wet, extinction_per_m=0.02, threshold_counts=0.2)  # 0.5·e^(-1.6) = 0.10 < 0.2
    assert s2["lost_extinction_expected"] == 0.25
    assert s["p95_ratio"] == pytest.approx(np.percentile([10.0, 20.0], 95) / np.percentile([10, 20, 30, 40], 95))
    assert 0 < s2["max_range_ratio"] < s["max_range_ratio"] < 1


def test_wall_intensity_is_attenuated_by_exactly_two_way_beer_lambert():
    from test_synth_scene import prims

    from denserradar.synth.config import WeatherConditionConfig
    from denserradar.synth.lidar import simulate_lidar
    from denserradar.synth.scene import CONCRETE, Ground

    cfg = SynthConfig()
    cfg.lidar.weather_model = "measured"
    cfg.lidar.dropout_probability = 0.0
    pose = np.eye(4)
    pose[2, 3] = 1.9
    wall = prims(boxes=[([30.0, 0, 2.0], [0.4, 60.0, 4.0], 0.0, CONCRETE)])
    kw = dict(ground=Ground(0.0, 0.0, 0.0), prims=wall, cfg=cfg.lidar, columns=256, materials=cfg.materials)
    clear = simulate_lidar(pose, weather=WeatherConditionConfig(), rng=np.random.default_rng(0), **kw)
    haze = WeatherConditionConfig(visibility_m=2000.0)  # σ = 3.912 / 2 km, no precipitation
    hazy = simulate_lidar(pose, weather=haze, rng=np.random.default_rng(0), **kw)
    sigma = lidar_extinction_per_m(haze, cfg.lidar.weather_physics)
    front = (clear[:, 0] > 25) & (np.abs(clear[:, 2]) < 1.5) & (hazy[:, 0] > 25)
    assert front.sum() > 100
    r_true = np.linalg.norm(clear[front, :3], axis=1)  # ± 2 cm range noise: the ratio holds to 2σ · 5 cm
    ratio = hazy[front, 3] / clear[front, 3]
    np.testing.assert_allclose(ratio, np.exp(-2 * sigma * r_true), rtol=2 * sigma * 0.1)


def test_cycle_weather_gives_every_condition_once_per_seven_sequences_on_the_same_streets():
    from denserradar.synth.config import WEATHER_CONDITIONS
    from denserradar.synth.sequence import SequenceSimulator

    cyc = SynthConfig(preset="mini", frames=1, seed=7, weather="cycle")
    names = [SequenceSimulator(cyc, sequence_index=i).weather_name for i in range(9)]
    assert names == list(WEATHER_CONDITIONS) + list(WEATHER_CONDITIONS[:2])
    # no draw: sequence 3 (fog) has the streets of the same seed's single-weather world
    fog = SequenceSimulator(SynthConfig(preset="mini", frames=1, seed=7, weather="fog"), sequence_index=2)
    assert SequenceSimulator(cyc, sequence_index=2).calibration == fog.calibration
