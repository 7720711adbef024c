# Training settings for the `kradar-angles` simulated grid: K-Radar's angular resolution (37 elevation x
# 107 azimuth bins at 1 deg, +-18 / +-53 deg, as info_arr.mat) with range cut to its first 64 bins (0-29.2 m
# at 0.463 m) and Doppler to 16 bins over the same +-1.93 m/s (16 x 64 x 37 x 107 -> GT 128 x 74 x 214):
#   denserradar synth data/angles --preset kradar-angles --n-sequences 3 --frames 60
#   denserradar gt data/angles data/angles_gt --config configs/paper_angles.yaml
#   denserradar train --config configs/paper_angles.yaml --data data/angles --gt data/angles_gt --out runs/angles
# Only the keys that differ from the defaults are listed; `denserradar config show -c THIS` prints the rest.
synth:
  preset: kradar-angles
gt:
  window: 10            # t: +-10 LiDAR frames stitched (paper)
model:
  loss:
    focal_weight: 20.0  # as configs/mini.yaml: the paper's 700 lost RPCD at small budgets on the mini grid
                        # (benchmarks/model.md); not re-tuned on this grid
train:
  data:
    elevation_rows: [7, 30]   # the 23 rows (+11..-11 deg) inside the simulated OS2-64's +-11.25 deg
                              # (RadarGrid.elevation_rows_within, as pipeline/demo.py does for mini);
                              # the paper's official crop on real K-Radar is [8, 28]
  steps: 120
  batch_size: 1         # one step at batch 1: 0.44-0.54 s on the 2-core CPU at load ~3 (benchmarks/scale.md, 2026-12-25)
  lr: 0.002
  val_every: 0
  checkpoint_every: 60
  log_every: 20
  tensorboard: false
