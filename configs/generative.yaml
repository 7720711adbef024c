# A generative detector under the same protocol (issue 26): DenserRadar (A) and conditional flow matching
# (models/flowmatch.py, registry name flowmatch) trained on the same world with the same recipe and the same
# number of steps (480, batch 2, lr 0.002: a step-matched comparison), 3 training seeds, scored on the training
# world's held-out frames and on four unseen worlds at the fixed point budgets:
#   denserradar experiment --config configs/generative.yaml --out generative_out
# World: 3 mini sequences x 60 frames, seed 7, clear (the demo's world until 2026-12-24), the demo's model and
# loss. Test worlds: 101 (clear) and 202 (heavy snow), 1 x 30 frames, the scale study's development worlds;
# 505 (clear) and 606 (heavy snow), 2 x 30 frames, report worlds no setting was chosen on.
# configs/velocity.yaml, pointed at the same folder, adds the velocity-head runs and reuses everything else.
# Every step resumes after a kill.
#
# Measured 2026-12-24 (2-core CPU, nothing else running): 25 min 8 s wall from an empty folder (DenserRadar
# 3 x 144 s, flowmatch 3 x 177 s for 480 steps; cube OS-CFAR 178 s; benchmarks/generative.md) <= 60 min.
synth:
  preset: mini
  sequences: 3
  frames: 60
  seed: 7                       # the development world (recipes were chosen on it)
gt:
  window: 10
model:
  loss:
    focal_weight: 20.0          # λ_F of both models' hybrid loss (flowmatch applies it to its endpoint)
train:
  steps: 120
  batch_size: 2
  lr: 0.002
  val_every: 0
  checkpoint_every: 60
  log_every: 20
  tensorboard: false
  data:
    elevation_rows: [2, 14]     # the rows inside the simulated OS2-64's ±11.25° (pipeline/demo.py)
experiment:
  out: generative_out
  figure_frames: 2
  workers: 2
  seeds: [0, 1, 2]
  cfar_domains: [cube]          # the paper's CFAR baselines only (polar CFAR: configs/ablation_mini.yaml)
  runs:
    denserradar: {label: "DenserRadar (A)", table: comparison, coverage_row: true, train: {steps: 480}}
    # model.flowmatch (models/config.py, FlowMatchConfig) in the run's overrides, so DenserRadar's config and
    # hash stay the demo's: sampling_steps K Euler steps, samples S draws averaged per voxel, sampling_seed
    # seeds every frame's noise with its key (detections are reproducible)
    flowmatch: {label: "Flow matching (K = 2)", table: comparison, train: {steps: 480},
                model: {name: flowmatch, flowmatch: {sampling_steps: 2, samples: 1, sampling_seed: 0}}}
  test_worlds:
    unseen_clear:
      label: "unseen streets (seed 101), clear"
      synth: {seed: 101, sequences: 1, frames: 30}
    unseen_snow:
      label: "unseen streets (seed 202), heavy snow"
      synth: {seed: 202, sequences: 1, frames: 30, weather: heavysnow}
    report_clear:
      label: "report streets (seed 505), clear"
      synth: {seed: 505, sequences: 2, frames: 30}
    report_snow:
      label: "report streets (seed 606), heavy snow"
      synth: {seed: 606, sequences: 2, frames: 30, weather: heavysnow}
