# The scale study's largest point on K-Radar's angular grid (issue 23, item 2): configs/scale.yaml's recipe,
# world seeds, split, steps and test worlds on the `kradar-angles` preset (37 elevation x 107 azimuth bins at 1°
# as K-Radar's info_arr.mat, range cut to 64 bins = 0-29.2 m and Doppler to 16 bins over the same ±1.93 m/s;
# configs/paper_angles.yaml), A (dense stitched GT) against D (single-frame GT):
#   denserradar experiment --config configs/scale_angles.yaml --out runs/scale_angles
# A training step at batch 2 is ~0.9 s on the 2-core CPU at load ~3 (benchmarks/scale.md, 2026-12-25), so the two
# 4000-step trainings are ~2 h; simulating and building GT for the 2,040 frames on the finer grid come first
# (~55 min). Disk: ~24 MB a frame, ~60 GB with the test worlds and the training cache (benchmarks/scale.md,
# "One training step on kradar-angles"). A killed run resumes with the same command.
synth:
  preset: kradar-angles
  sequences: 34                 # 2,040 frames -> 1,420 training frames (blocks split: 400 val, 220 in gaps)
  frames: 60
  seed: 7                       # the demo's kind of world (its development seed), more streets of it
gt:
  window: 10
model:
  loss:
    focal_weight: 20.0          # λ_F: the paper's 700 loses RPCD at small budgets on this grid (benchmarks/model.md)
train:
  steps: 4000                   # ~5.6 epochs of 1,420 frames at batch 2 (the demo: 120 steps, 2 epochs of 120)
  batch_size: 2
  lr: 0.002
  val_every: 0
  checkpoint_every: 200
  log_every: 100
  tensorboard: false
  data:
    elevation_rows: [7, 30]     # the 23 rows (±11°) inside the simulated OS2-64's ±11.25° (configs/paper_angles.yaml)
  detect:
    min_score: 1.0e-4           # candidates down to p > 1e-4: at 4000 steps D put fewer than 4,850 voxels per
                                # frame above the default 0.01 (3,575-4,513 per world), so its ∼4850 row held fewer points
experiment:
  out: runs/scale_angles
  figure_frames: 2
  workers: 2
  seeds: [0]
  cfar_methods: [ca]            # the issue's baselines: the devkit's cube CA-CFAR and the polar CA-CFAR
  cfar_domains: [cube, polar]
  ungated_gt_column: true       # every method also against GT without the radar gate (issue 23, item 3)
  score_training_world: false   # scored on unseen worlds only
  runs:
    denserradar: {label: "DenserRadar (A)", table: both, coverage_row: true}  # + one point per native cell first
    # D keeps A's gap of 10 frames around the held-out blocks (its own GT window is 0): without it D trained on
    # 1,640 frames to A's 1,420 (benchmarks/scale.md, "Two things the first run got wrong"); RPD-Net likewise
    single_frame_gt: {label: "D: single-frame GT", gt: single, train: {data: {gap_frames: 10}}}
  test_worlds:
    dev_clear:
      label: "development streets (seed 101), clear"
      synth: {seed: 101, sequences: 1, frames: 30}
    dev_snow:
      label: "development streets (seed 202), heavy snow"
      synth: {seed: 202, sequences: 1, frames: 30, weather: heavysnow}
    report_clear:
      label: "report streets (seed 505), clear"
      synth: {seed: 505, sequences: 2, frames: 30}
    report_snow:
      label: "report streets (seed 606), heavy snow"
      synth: {seed: 606, sequences: 2, frames: 30, weather: heavysnow}
