# Table III (A-D) on the demo's world: the demo's settings (pipeline/demo.py) with the default runs
# A (DenserRadar), B (no attention), C (focal at the end only), D (single-frame GT) and RPD-Net:
#   denserradar experiment --config configs/ablation_mini.yaml --out demo_out
# Pointed at a finished `denserradar demo` folder it reuses its world, GT, A's and RPD-Net's
# checkpoints and the CFAR clouds (same configs, same hashes) and trains only B, C and D.
# tests/test_pipeline.py checks that these sections equal the demo's.
synth:
  preset: mini
  sequences: 3
  frames: 60
  seed: 7                       # the development world (recipes were chosen on it)
  weather: "normal,rain,heavysnow"   # one sequence each (the demo's mix, issue 24)
gt:
  window: 10
model:
  loss:
    focal_weight: 20.0          # λ_F: the paper's 700 loses RPCD at small budgets on this grid (benchmarks/model.md)
train:
  steps: 300
  batch_size: 2
  lr: 0.002
  val_every: 0
  checkpoint_every: 100
  log_every: 20
  tensorboard: false
  data:
    elevation_rows: [2, 14]     # the rows inside the simulated OS2-64's ±11.25° (pipeline/demo.py)
experiment:
  out: demo_out
  figure_frames: 2
  workers: 2
  seeds: [0, 1, 2]
  cfar_domains: [cube, polar]
  cfar_skip: [os/cube]          # the demo's rows (pipeline/demo.py: its costliest step bought training steps)
  native_gt_column: true        # beyond the demo (which leaves it out for time): the native-resolution GT column
  runs:
    denserradar: {label: "DenserRadar (A)", table: both, coverage_row: true}
    no_attention: {label: "B: no attention", model: {attention: none}}
    focal_last: {label: "C: focal at the end only", model: {loss: {kind: focal_last}}}
    single_frame_gt: {label: "D: single-frame GT", gt: single}
    rpdnet: {label: "RPD-Net", model: {name: rpdnet}, gt: single_native, table: comparison,
             train: {steps: 150}, seeds: [0]}
  test_worlds:                  # reporting worlds (pipeline/demo.py): no recipe was chosen on them
    unseen_clear:
      label: "unseen streets (seed 303), clear"
      synth: {seed: 303, sequences: 1, frames: 30, weather: normal}
    unseen_rain:
      label: "unseen streets (seed 313), rain"
      synth: {seed: 313, sequences: 1, frames: 30, weather: rain}
    unseen_snow:
      label: "unseen streets (seed 404), heavy snow"
      synth: {seed: 404, sequences: 1, frames: 30, weather: heavysnow}
