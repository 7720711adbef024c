# The controlled old-world comparison of configs/allweather.yaml (issue 24: "report old and new side by side"):
# the same training world (seed 7, 14 x 30 frames cycling the seven K-Radar conditions), the same test seeds and
# weathers (707-1111), the same default recipe, steps and seeds, but the world before the fairer one: the legacy
# radar (ideal array, no TDM motion phase, clutter redrawn per frame, mirror ghosts, the old RCS) and the legacy
# LiDAR weather. Only the world differs, so every ratio against configs/allweather.yaml's is the world's effect:
#   denserradar experiment --config configs/allweather_legacy.yaml --out runs/allweather_legacy
#   python benchmarks/weather_report.py runs/allweather_legacy      # beside: runs/allweather
# (~30 min on the idle 2-core CPU: 3 trainings x 1000 steps; the cube CA-CFAR only, the issue's baseline.)
synth:
  preset: mini
  sequences: 14                 # two of each condition (weather: cycle): 420 frames
  frames: 30
  seed: 7
  weather: cycle                # sequence i gets condition i mod 7: normal, overcast, fog, rain, sleet, lightsnow, heavysnow
  # lidar.weather_model legacy and no radar block: the defaults, i.e. the world before issue 24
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
  out: runs/allweather_legacy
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
