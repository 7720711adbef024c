# The all-weather recipe (issue 24, item 2) against the default one, trained on a world that mixes the seven
# K-Radar conditions and scored on unseen worlds in clear air, rain, fog, sleet and heavy snow:
#   denserradar experiment --config configs/allweather.yaml --out runs/allweather
#   denserradar experiment --config configs/allweather.yaml --check      # validate only
# Runs (DenserRadar, the demo's model and loss, 3 training seeds each):
#   default     absolute dB normalised by the training world's statistics (train.data.input_reference dataset)
#   allweather  each frame's own noise floor per range bin subtracted first (input_reference noise_floor): a
#               global gain or a radome loss of signal and noise alike leaves the input unchanged
#   gain_aug    the default input with a random global gain of up to ±6 dB per training frame (gain_augment_db;
#               the wet-radome losses of the world are 0.5-4 dB two-way)
# The world: LiDAR weather from published optics (lidar.weather_model measured: benchmarks/synth.md, "LiDAR
# weather"), so the GT of every adverse sequence loses far points and gains particle returns as a real LiDAR's
# would, plus the fair-world radar effects of configs/fair_world.yaml. Recipes are chosen on the training world
# (seed 7, the development seed) only; the five test worlds have seeds no recipe was chosen on.
# Training length: the demo's 120 steps under-train (issue 24: 8x the steps changes the heavy-snow ratios);
# 1000 steps here, ~6 epochs of the ~330 training frames; 7 trainings (gain_aug one seed) at ~0.4 s a step on
# this world (idle) ≈ 50 min plus simulation, GT, CFAR and scoring (benchmarks/synth.md has the measured run).
synth:
  preset: mini
  sequences: 14                 # two of each condition (weather: cycle): 420 frames
  frames: 30
  seed: 7
  weather: cycle                # sequence i gets condition i mod 7: normal, overcast, fog, rain, sleet, lightsnow, heavysnow
  lidar:
    weather_model: measured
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
  out: runs/allweather
  figure_frames: 2
  workers: 2
  seeds: [0, 1, 2]
  cfar_methods: [ca, os]
  cfar_domains: [cube]          # the devkit's cube CFAR: the issue's baseline
  score_training_world: false   # scored on unseen worlds only
  runs:
    default: {label: "DenserRadar, default recipe", table: both}
    allweather: {label: "DenserRadar, all-weather (noise-floor input)", table: both,
                 train: {data: {input_reference: noise_floor}}}
    gain_aug: {label: "DenserRadar, gain augmentation ±6 dB", table: ablation, seeds: [0],
               train: {data: {gain_augment_db: 6.0}}}   # the ablation: one seed (the two recipes have three)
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
