# The demo's training settings for the `mini` simulated grid (16 x 128 x 16 x 48 -> GT 256 x 32 x 96),
# for use from the CLI:  denserradar train --config configs/mini.yaml --data DATA --gt GT --out RUN
# (tests/test_pipeline.py checks that it matches `denserradar demo`).
model:
  loss:
    focal_weight: 20.0   # the paper's 700 loses RPCD at small budgets on this grid (benchmarks/model.md)
train:
  data:
    elevation_rows: [2, 14]   # the rows inside the simulated OS2-64's +-11.25 deg (pipeline/demo.py)
  steps: 300            # the demo's three seeds at 300 steps (issue 23: training length first; pipeline/demo.py)
  batch_size: 2
  lr: 0.002
  val_every: 0
  checkpoint_every: 100
  log_every: 20
  tensorboard: false
