"""configs/allweather.yaml: the all-weather recipe against the default on a world of all seven conditions."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_allweather_experiment_config():
    from denserradar.pipeline.config import check_worlds, load_experiment_config, world_synth
    from denserradar.pipeline.runner import run_config
    from denserradar.synth.config import WEATHER_CONDITIONS, sequence_weather

    cfg = load_experiment_config(REPO / "configs" / "allweather.yaml")
    check_worlds(cfg)
    assert cfg.synth.lidar.weather_model == "measured" and cfg.synth.weather == "cycle"
    trained_on = {sequence_weather(cfg.synth.weather, i, None) for i in range(cfg.synth.sequences)}
    assert trained_on == set(WEATHER_CONDITIONS)
    worlds = {k: world_synth(cfg, w) for k, w in cfg.experiment.test_worlds.items()}
    assert {w.weather for w in worlds.values()} == {"normal", "rain", "fog", "sleet", "heavysnow"}
    assert {w.seed for w in worlds.values()} == {707, 808, 909, 1010, 1111}
    assert all(w.lidar.weather_model == "measured" and w.sequences == 1 and w.frames == 30 for w in worlds.values())
    from denserradar.train.config import TrainConfig

    runs = {k: TrainConfig.model_validate(run_config(cfg, r)["train"]).data for k, r in cfg.experiment.runs.items()}
    assert runs["default"].input_reference == "dataset" and runs["default"].gain_augment_db == 0.0
    assert runs["allweather"].input_reference == "noise_floor"
    assert runs["gain_aug"].gain_augment_db == 6.0 and runs["gain_aug"].input_reference == "dataset"


def test_allweather_legacy_config_differs_only_by_the_world():
    """configs/allweather_legacy.yaml is the controlled old-world twin: the same training world, recipe, steps,
    seeds and test worlds as configs/allweather.yaml, with the legacy radar and LiDAR weather."""
    from denserradar.pipeline.config import check_worlds, load_experiment_config, world_synth
    from denserradar.synth.config import SynthConfig

    fair = load_experiment_config(REPO / "configs" / "allweather.yaml")
    legacy = load_experiment_config(REPO / "configs" / "allweather_legacy.yaml")
    check_worlds(legacy)
    default = SynthConfig()
    assert legacy.synth.lidar == default.lidar and legacy.synth.radar == default.radar
    assert fair.synth.radar != default.radar and fair.synth.lidar.weather_model == "measured"
    f, g = fair.model_dump(), legacy.model_dump()
    for d in (f, g):
        d["synth"].pop("radar"), d["synth"].pop("lidar")
        d["experiment"].pop("out"), d["experiment"].pop("cfar_methods")
        d["experiment"]["runs"] = {"default": d["experiment"]["runs"]["default"]}
    assert f == g
    assert legacy.experiment.cfar_methods == ["ca"] and list(legacy.experiment.runs) == ["default"]
    worlds = {k: world_synth(legacy, w) for k, w in legacy.experiment.test_worlds.items()}
    assert all(w.radar == default.radar and w.lidar == default.lidar for w in worlds.values())


def test_allweather_fair_radar_config_is_the_radar_half():
    """configs/allweather_fair_radar.yaml has configs/allweather.yaml's radar and the legacy LiDAR weather, and is
    otherwise configs/allweather_legacy.yaml: each twin differs from it by one half of the world."""
    from denserradar.pipeline.config import check_worlds, load_experiment_config, world_synth
    from denserradar.synth.config import SynthConfig

    fair = load_experiment_config(REPO / "configs" / "allweather.yaml")
    legacy = load_experiment_config(REPO / "configs" / "allweather_legacy.yaml")
    half = load_experiment_config(REPO / "configs" / "allweather_fair_radar.yaml")
    check_worlds(half)
    default = SynthConfig()
    assert half.synth.radar == fair.synth.radar != default.radar
    assert half.synth.lidar == legacy.synth.lidar == default.lidar
    h, g = half.model_dump(), legacy.model_dump()
    for d in (h, g):
        d["synth"].pop("radar"), d["experiment"].pop("out")
    assert h == g
    worlds = {k: world_synth(half, w) for k, w in half.experiment.test_worlds.items()}
    assert all(w.radar == fair.synth.radar and w.lidar == default.lidar for w in worlds.values())
