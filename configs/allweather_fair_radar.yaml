# The radar half of the controlled comparison of configs/allweather.yaml and configs/allweather_legacy.yaml
# (issue 24): the fairer world's radar (per-channel gain/phase errors and coupling, fixed clutter, persistent
# multipath, measured per-class RCS, TDM-MIMO motion phase, wheel micro-Doppler) with the legacy LiDAR weather.
# Everything else is both twins' (training world seed 7, 14 x 30 frames cycling the seven K-Radar conditions,
# test seeds 707-1111, the default recipe, 1000 steps, seeds 0-2, the cube CA-CFAR). Against allweather_legacy.yaml
# only the radar differs; against allweather.yaml only the LiDAR weather (so the GT) differs:
#   denserradar experiment --config configs/allweather_fair_radar.yaml --out runs/allweather_fair_radar
#   python benchmarks/weather_report.py runs/allweather_fair_radar   # beside: runs/allweather, runs/allweather_legacy
# (~35 min on the idle 2-core CPU: 3 trainings x 1000 steps.)
synth:
  preset: mini
  sequences: 14                 # two of each condition (weather: cycle): 420 frames
  frames: 30
  seed: 7
  weather: cycle                # sequence i gets condition i mod 7: normal, overcast, fog, rain, sleet, lightsnow, heavysnow
  # lidar.weather_model legacy (the default): the LiDAR weather before issue 24
  radar:                        # the fair world (configs/fair_world.yaml; sources in benchmarks/synth.md)
    channel_gain_error_db: 0.7
    channel_phase_error_deg: 4.0
    channel_coupling_db: -25.0
    clutter_fixed_in_world: true
    multipath_fresnel: true
    rcs_class_gain_db: {"Bus or Truck": 8.0, "Sedan": 3.0}
    tdm_tx_slots: 4
    tdm_compensation: doppler
    micro_doppler_wheels: true
gt:
  window: 10
model:
  loss:
    focal_weight: 20.0          # λ_F as in the demo (benchmarks/model.md)
train:
  steps: 1000
  batch_size: 2
  lr: 0.002
  val_every: 0
  checkpoint_every: 200
  log_every: 50
  tensorboard: false
  data:
    elevation_rows: [2, 14]     # the rows inside the simulated OS2-64's ±11.25° (pipeline/demo.py)
experiment:
  out: runs/allweather_fair_radar
  figure_frames: 2
  workers: 2
  seeds: [0, 1, 2]
  cfar_methods: [ca]            # the issue's baseline (the fair run also has the cube OS-CFAR)
  cfar_domains: [cube]          # the devkit's cube CFAR: the issue's baseline
  score_training_world: false   # scored on unseen worlds only
  runs:
    default: {label: "DenserRadar, default recipe", table: both}
  test_worlds:
    clear:
      label: "unseen streets (seed 707), clear"
      synth: {seed: 707, sequences: 1, frames: 30, weather: normal}
    rain:
      label: "unseen streets (seed 808), rain"
      synth: {seed: 808, sequences: 1, frames: 30, weather: rain}
    fog:
      label: "unseen streets (seed 909), fog"
      synth: {seed: 909, sequences: 1, frames: 30, weather: fog}
    sleet:
      label: "unseen streets (seed 1010), sleet"
      synth: {seed: 1010, sequences: 1, frames: 30, weather: sleet}
    heavysnow:
      label: "unseen streets (seed 1111), heavy snow"
      synth: {seed: 1111, sequences: 1, frames: 30, weather: heavysnow}
