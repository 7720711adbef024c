"""LiDAR weather-noise removal (DROR): hand case, a naive reference, and a simulated snowy scan."""

import numpy as np
import pytest

from denserradar.gt.weather import (
    azimuth_resolution_from_rings,
    dror_outliers,
    dror_outliers_organised,
    elevation_resolution_from_rings,
    fog_outliers,
    removal_scores,
    weather_is_fog,
    weather_wants_filter,
)
from denserradar.synth.config import SynthConfig
from denserradar.synth.lidar import simulate_lidar
from denserradar.synth.scene import CONCRETE, METAL, Ground, Primitives


def test_dror_hand_case():
    # a 5 × 5 patch at 10 m with 5 cm spacing, and one isolated point at 3 m
    a, b = np.meshgrid(np.arange(5) * 0.05, np.arange(5) * 0.05)
    patch = np.stack([np.full(25, 10.0), a.ravel(), b.ravel()], 1)
    pts = np.concatenate([patch, [[3.0, 0.0, 0.0]]])
    # radius at 10 m: 3 · 10 · 0.2° = 0.105 m ≥ the 5 cm spacing: ≥ 3 neighbours for every patch point
    out = dror_outliers(pts, azimuth_resolution_deg=0.2)
    assert out.tolist() == [False] * 25 + [True]
    # beyond max_range_m nothing is tested
    assert not dror_outliers(pts, azimuth_resolution_deg=0.2, max_range_m=2.0).any()
    with pytest.raises(ValueError):
        dror_outliers(pts, azimuth_resolution_deg=0.0)


def test_dror_matches_a_naive_count():
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.uniform(-8, 8, (400, 3)), rng.normal(0, 0.3, (300, 3)) + [5, 0, 0]])
    out = dror_outliers(pts, azimuth_resolution_deg=1.0, beta=3.0, min_neighbours=3, min_radius_m=0.04,
                        max_range_m=9.0)
    r_xy = np.hypot(pts[:, 0], pts[:, 1])
    radius = np.maximum(0.04, 3.0 * r_xy * np.deg2rad(1.0))
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    neighbours = (d <= radius[:, None]).sum(1) - 1
    naive = (neighbours < 3) & (r_xy <= 9.0)
    assert out.tolist() == naive.tolist()
    assert 0 < naive.sum() < len(pts)


def test_weather_words_and_resolution():
    assert weather_wants_filter("heavysnow") and weather_wants_filter("Rain") and weather_wants_filter("fog")
    assert weather_wants_filter("sleet") and not weather_wants_filter("normal") and not weather_wants_filter("overcast")
    az = np.deg2rad(np.arange(0, 360, 360 / 2048))[::3]  # every third column returned
    xyz = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], 1).repeat(2, axis=0) * 10
    ring = np.tile([0, 1], len(az))
    assert azimuth_resolution_from_rings(xyz, ring, 0.35) == pytest.approx(3 * 360 / 2048)
    assert azimuth_resolution_from_rings(xyz, None, 0.35) == 0.35
    # two rings 0.5° apart
    el = np.deg2rad(np.where(ring == 0, 0.0, 0.5))
    xyz2 = np.stack([np.cos(el) * xyz[:, 0] / 10, np.cos(el) * xyz[:, 1] / 10, np.sin(el)], 1) * 10
    assert elevation_resolution_from_rings(xyz2, ring, 0.0) == pytest.approx(0.5)


def test_removal_scores_hand_case():
    s = removal_scores(np.array([1, 1, 0, 0, 1], bool), np.array([1, 0, 1, 0, 1], bool))
    assert s["precision"] == pytest.approx(2 / 3) and s["recall"] == pytest.approx(2 / 3)


def _street(pole_xy) -> Primitives:
    """Three concrete walls around the sensor and one metal pole (0.1 m radius, 5 m tall) at ``pole_xy``."""
    B = 3
    return Primitives(np.array([[12.0, 0, 2.0], [0.0, 9.0, 3.0], [-15.0, 0.0, 3.0]]),
                      np.array([[0.4, 30.0, 4.0], [40.0, 0.5, 6.0], [0.5, 20.0, 6.0]]), np.zeros(B),
                      np.array([CONCRETE] * B), np.full(B, -1), np.array([[*pole_xy, 0.0]]), np.array([0.1]),
                      np.array([5.0]), np.array([METAL]), np.array([-1]))


def test_dror_on_a_simulated_heavy_snow_scan():
    """Particles injected by the simulator (heavy snow) are removed with high precision and recall; the
    walls, pole and ground of a clear scan lose almost nothing."""
    cfg = SynthConfig()
    prims = _street(pole_xy=(6.0, -4.0))
    pose = np.eye(4)
    pose[2, 3] = 1.9
    kw = {"ground": Ground(0.0, 0.0, 0.0), "prims": prims, "cfg": cfg.lidar, "columns": 1024,
          "materials": cfg.materials, "return_particles": True}
    snow, particle = simulate_lidar(pose, weather=cfg.weather_for("heavysnow"), rng=np.random.default_rng(1), **kw)
    has = np.linalg.norm(snow[:, :3], axis=1) > 0.5
    removed = np.zeros(len(snow), bool)
    res = azimuth_resolution_from_rings(snow[has, :3], snow[has, 6], 0.35)
    assert res == pytest.approx(360 / 1024, rel=0.01)
    removed[has] = dror_outliers(snow[has, :3], azimuth_resolution_deg=res)
    s = removal_scores(removed[has], particle[has])
    assert s["particles"] > 200
    assert s["recall"] > 0.9 and s["precision"] > 0.8
    # the range-image version removes exactly the same points (rings 1.4° apart: α = max(column, ring step))
    alpha = max(res, elevation_resolution_from_rings(snow[has, :3], snow[has, 6], 0.0))
    tree = dror_outliers(snow[has, :3], azimuth_resolution_deg=alpha)
    image = dror_outliers_organised(snow[has, :3], snow[has, 6], azimuth_resolution_deg=alpha, column_step_deg=res)
    assert tree.sum() > 200 and image.tolist() == tree.tolist()
    clear, none = simulate_lidar(pose, weather=cfg.weather_for("normal"), rng=np.random.default_rng(1), **kw)
    assert not none.any()
    hc = np.linalg.norm(clear[:, :3], axis=1) > 0.5
    lost = dror_outliers(clear[hc, :3], azimuth_resolution_deg=res)
    assert lost.mean() < 0.01


def test_dror_organised_hand_case():
    # rings 0.5° apart, columns 0.2°: a 5 × 5 patch around 10 m ahead, one lone return at 3 m in the same
    # window of cells, one at 0.6 m (nearer than SR_min / (β α): the k-d tree branch) next to two others
    el, az = np.meshgrid(np.deg2rad(np.arange(5) * 0.5), np.deg2rad(np.arange(5) * 0.2), indexing="ij")
    patch = 10.0 * np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    lone = 3.0 * np.array([[np.cos(np.deg2rad(0.4)), np.sin(np.deg2rad(0.4)), 0.0]])
    close = np.array([[0.6, 0.0, 0.0], [0.62, 0.0, 0.0], [0.6, 0.02, 0.0], [0.6, 0.0, 0.035]])
    pts = np.concatenate([patch, lone, close])
    ring = np.concatenate([np.repeat(np.arange(5), 5), [0], [0, 0, 0, 0]])
    # SR at 10 m: 3 · 10 · 0.5° = 0.26 m: the patch (0.035 m columns, 0.087 m rings) keeps its points;
    # near the sensor SR = 0.04 m: [0.6, 0, 0] has the three others within it (0.02, 0.02, 0.035 m); the others
    # are 0.028 m (two of them) or 0.0403 m apart: two, two and one neighbours
    out = dror_outliers_organised(pts, ring, azimuth_resolution_deg=0.5, column_step_deg=0.2)
    assert out.tolist() == [False] * 25 + [True] + [False, True, True, True]
    assert out.tolist() == dror_outliers(pts, azimuth_resolution_deg=0.5).tolist()
    with pytest.raises(ValueError, match="ring values"):
        dror_outliers_organised(pts, ring[:-1], azimuth_resolution_deg=0.5, column_step_deg=0.2)


def test_dror_organised_matches_the_tree_on_random_scans():
    """Exact equality with the k-d tree version: rings of uneven spacing, several returns per cell, returns
    across the azimuth seam, points near the sensor, a few isolated points among surfaces."""
    rng = np.random.default_rng(5)
    for trial in range(3):
        n = 6000
        ring = rng.integers(0, 16, n)
        el = np.deg2rad(-15 + ring * 2.0 + rng.normal(0, 0.05, n) + (ring > 8) * 0.7)
        az = rng.uniform(-np.pi, np.pi, n)
        rng_m = np.where(rng.random(n) < 0.1, rng.uniform(0.3, 40, n), 8 + 4 * np.sin(3 * az) + 0.5 * ring / 16)
        pts = rng_m[:, None] * np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1)
        for alpha, step in ((2.0, 0.4), (0.5, 0.5), (3.0, 1.7)):
            tree = dror_outliers(pts, azimuth_resolution_deg=alpha, max_range_m=30.0)
            image = dror_outliers_organised(pts, ring, azimuth_resolution_deg=alpha, column_step_deg=step,
                                            max_range_m=30.0, chunk=1000)
            assert 0 < tree.sum() < n
            assert image.tolist() == tree.tolist(), (trial, alpha, step)


def test_dror_organised_finds_a_neighbour_at_the_edge_of_its_window():
    """p has three neighbours, the third at 0.999 SR where a tangent from the sensor touches p's sphere: the
    largest azimuth offset a neighbour can have (asin(SR / r) = 6.005° = 15.01 column steps of 0.4°); the
    cells put it 16 columns away. A window narrower than the bound misses it and calls p noise."""
    alpha, step, r = 2.0, 0.4, 10.0
    sr = 3.0 * r * np.deg2rad(alpha)
    az_p = np.deg2rad(0.495 * step)
    d = 0.999 * sr
    az = np.array([az_p, az_p - np.deg2rad(step), az_p - np.deg2rad(2 * step), az_p + np.arcsin(d / r)])
    rad = np.array([r, r, r, np.sqrt(r * r - d * d)])
    pts = np.stack([rad * np.cos(az), rad * np.sin(az), np.zeros(4)], 1)
    assert np.linalg.norm(pts[3] - pts[0]) == pytest.approx(d)
    ring = np.zeros(4, dtype=int)
    tree = dror_outliers(pts, azimuth_resolution_deg=alpha)
    image = dror_outliers_organised(pts, ring, azimuth_resolution_deg=alpha, column_step_deg=step)
    assert not tree[0] and image.tolist() == tree.tolist()


# ------------------------------------------------------------------------------ fog: the dark near-return filter
def test_fog_outliers_hand_case():
    xyz = np.array([[2.0, 0, 0], [0, 2.0, 0.5], [8.0, 0, 0], [0.0, 0, 0], [4.99, 0, 0], [5.0, 0, 0]])
    refl = np.array([5.0, 31.0, 5.0, 0.0, 10.0, 5.0])
    # dark and near: out; bright near, dark far, the origin (no return), at exactly 5 m (not < 5): kept
    assert fog_outliers(xyz, refl).tolist() == [True, False, False, False, True, False]
    assert fog_outliers(xyz, refl, max_reflectivity=4.0).tolist() == [False] * 6
    assert weather_is_fog("fog") and weather_is_fog("Mist") and not weather_is_fog("heavysnow")
    with pytest.raises(ValueError):
        fog_outliers(xyz, refl[:3])
    with pytest.raises(ValueError):
        fog_outliers(xyz, refl, max_range_m=0.0)


def _scan(weather: str, model: str = "measured"):
    cfg = SynthConfig(lidar={"weather_model": model})
    prims = _street(pole_xy=(3.0, -2.0))
    pose = np.eye(4)
    pose[2, 3] = 1.9
    scan, particle = simulate_lidar(pose, ground=Ground(0.0, 0.0, 0.0), prims=prims, cfg=cfg.lidar, columns=1024,
                                    materials=cfg.materials, return_particles=True,
                                    weather=cfg.weather_for(weather), rng=np.random.default_rng(2))
    has = np.linalg.norm(scan[:, :3], axis=1) > 0.5
    return scan[has], particle[has]


def test_fog_shell_defeats_dror_and_the_dark_near_filter_removes_it():
    """A simulated fog bank (measured LiDAR weather) returns a dense shell around the sensor: DROR keeps most of
    it (every return has neighbours), the dark near-return filter removes it and no surface; on a clear scan it
    removes nothing, the pole at 3.6 m and the ground within 5 m included."""
    fog, particle = _scan("fog")
    assert particle.sum() > 1000
    res = max(azimuth_resolution_from_rings(fog[:, :3], fog[:, 6], 0.35),
              elevation_resolution_from_rings(fog[:, :3], fog[:, 6], 0.0))
    dror = dror_outliers_organised(fog[:, :3], fog[:, 6], azimuth_resolution_deg=res, column_step_deg=360 / 1024)
    assert removal_scores(dror, particle)["recall"] < 0.8  # a third or more kept (11 % removed on the all-weather world)
    dark = fog_outliers(fog[:, :3], fog[:, 5])
    s = removal_scores(dror | dark, particle)
    assert s["recall"] > 0.99 and s["precision"] > 0.95
    assert removal_scores(dark, particle)["precision"] == 1.0
    clear, none = _scan("normal")
    r = np.linalg.norm(clear[:, :3], axis=1)
    assert not none.any() and (r < 5).sum() > 100  # surfaces near the sensor exist
    assert not fog_outliers(clear[:, :3], clear[:, 5]).any()


def test_fog_filter_keys_enter_the_gt_hash_only_where_it_runs():
    """A GT folder of fog-free data keeps the hash it had before the fog filter existed (its files cannot change);
    one with a fog sequence, or the filter forced on, gets a new one."""
    from types import SimpleNamespace

    from denserradar.geometry.grid import RadarGrid
    from denserradar.gt.config import GTConfig
    from denserradar.gt.pipeline import FOG_FILTER_KEYS, GTPipeline

    grid = RadarGrid.mini()
    clear, fog = SimpleNamespace(description={"weather": "normal"}), SimpleNamespace(description={"weather": "fog"})
    auto = GTPipeline(GTConfig())
    assert not auto.fog_filter_runs([clear, clear]) and auto.fog_filter_runs([clear, fog])
    assert GTPipeline(GTConfig(weather_filter={"fog_filter": "on"})).fog_filter_runs([clear])
    assert not GTPipeline(GTConfig(weather_filter={"fog_filter": "off"})).fog_filter_runs([fog])
    other = GTPipeline(GTConfig(weather_filter={"fog_max_reflectivity": 20.0}))
    # without fog the thresholds cannot matter: same hash; with fog they do
    assert other.config_hash(grid, fog_filter_runs=False) == auto.config_hash(grid, fog_filter_runs=False)
    assert other.config_hash(grid, fog_filter_runs=True) != auto.config_hash(grid, fog_filter_runs=True)
    assert auto.config_hash(grid, fog_filter_runs=True) != auto.config_hash(grid, fog_filter_runs=False)
    # the fog-free hash is the config's hash without those keys: the hash of folders written before them
    from denserradar.config import config_hash

    gt = GTConfig().model_dump(mode="json")
    gt["weather_filter"] = {k: v for k, v in gt["weather_filter"].items() if k not in FOG_FILTER_KEYS}
    assert auto.config_hash(grid, fog_filter_runs=False) == config_hash({"gt": gt, "native_grid": grid.digest()})
