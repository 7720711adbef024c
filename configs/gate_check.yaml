# The GT-gate check on the demo's worlds (issue 23): the demo's experiment (pipeline/demo.py) with one more
# Table II column, every method scored against dense GT built without the radar-intensity gate
# (gt.gate: none) as well as against the gated GT of the demo:
#   denserradar experiment --config configs/gate_check.yaml --out demo_out
# Pointed at a finished `denserradar demo` folder it reuses its world, GT, checkpoints, detections and CFAR
# clouds (same configs, same hashes) and builds only each world's ungated GT (and the native-resolution GT of
# the native column, which the demo leaves out for time), then writes results/<world>/comparison_ungated/ beside
# comparison/ and lists them in summary.md.
# The gate ranks GT cells by the radar tensor the detectors see; this column shows what that does to the
# scores. tests/test_pipeline.py checks that these sections equal the demo's.
synth:
  preset: mini
  sequences: 3
  frames: 60
  seed: 7                       # the development world (recipes were chosen on it)
  weather: "normal,rain,heavysnow"   # one sequence each (the demo's mix, issue 24)
gt:
  window: 10                    # gate: top30 (the default) for the demo's GT; the extra column uses none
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
  ungated_gt_column: true       # the column this config adds: results/<world>/comparison_ungated
  runs:                         # the demo's two runs, with its labels
    denserradar: {label: DenserRadar, table: both, coverage_row: true}
    rpdnet: {label: RPD-Net, model: {name: rpdnet}, gt: single_native, table: comparison,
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
