# Points that carry their own velocity (issue 25): DenserRadar with the radial-velocity head (model.velocity_head,
# residual design: each native cell's measured Doppler phasor plus a learned correction) against the paper's model
# (each point copies its native cell's Doppler) and polar / cube CFAR, radar odometry downstream at 1940 points per
# frame with every method's per-point radial-velocity error against the GT voxel velocity (odometry --gt):
#   denserradar experiment --config configs/velocity.yaml --out generative_out
# World, GT, test worlds and the DenserRadar run are configs/generative.yaml's (the demo's world and recipe at 480
# steps), so pointed at its folder it trains only the velocity-head runs (the same recipe and steps: a
# step-matched comparison) and reuses everything else. 3 training seeds; every step resumes after a kill.
# Worlds: 101 (clear) and 202 (heavy snow) are the scale study's development worlds; 505 and 606 (2 x 30 frames
# each) are report worlds no setting was chosen on.
# Measured 2026-12-24 on the finished generative folder (2-core CPU, idle): 23 min 44 s (the head's runs 3 x 333-382 s;
# results in benchmarks/odometry.md, "Velocity head at 480 steps, 3 seeds").
synth:
  preset: mini
  sequences: 3
  frames: 60
  seed: 7                       # the development world (recipes were chosen on it)
gt:
  window: 10
model:
  loss:
    focal_weight: 20.0          # λ_F of the demo (benchmarks/model.md, "Loss balance")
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
  cfar_domains: [cube, polar]   # the issue's target is polar CA-CFAR's odometry
  runs:
    denserradar: {label: "DenserRadar (A)", table: comparison, coverage_row: true, train: {steps: 480}}
    velocity_head: {label: "DenserRadar + velocity head", table: comparison, coverage_row: true,
                    train: {steps: 480}, model: {velocity_head: true}}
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
