# The scale study's 10-sequence point (400 training frames x 960 steps, the study's a_f10_s960 / d_f10_s960 on `mini`)
# on K-Radar's angular grid: configs/scale_angles.yaml with 10 of its 34 sequences and 960 of its 4,000 steps, the
# largest point that fits this machine's disk (issue 23, item 2; the 34-sequence world needs ~60 GB):
#   denserradar experiment --config configs/scale_angles_f10.yaml --out runs/scale_angles_f10
# Streets are drawn per sequence (default_rng([seed, sequence, ...])), so its 10 sequences are the mini study's
# sequences 1-10; its blocks split is drawn over these 10 sequences (the mini point used the 34-sequence split
# restricted to them), so the training frames are the same streets, not the same frames. ~15 GB for the world,
# ~4 GB the test worlds, ~3 GB the training cache; four ~12-min trainings (A and D, seeds 0 and 1) at batch 2
# (0.71 s a step, 2-core CPU, load ~2) and A at 2,000 steps (~24 min). A killed run resumes with the same command.
synth:
  preset: kradar-angles
  sequences: 10                 # 600 frames (the mini study's sequences 1-10: 400 training frames there)
  frames: 60
  seed: 7                       # the demo's kind of world (its development seed), more streets of it
gt:
  window: 10
model:
  loss:
    focal_weight: 20.0          # λ_F: the paper's 700 loses RPCD at small budgets on this grid (benchmarks/model.md)
train:
  steps: 960                    # the mini study's 10-sequence point (~4.8 epochs of ~400 frames at batch 2)
  batch_size: 2
  lr: 0.002
  val_every: 0
  checkpoint_every: 200
  log_every: 100
  tensorboard: false
  data:
    elevation_rows: [7, 30]     # the 23 rows (±11°) inside the simulated OS2-64's ±11.25° (configs/paper_angles.yaml)
  detect:
    min_score: 1.0e-4           # candidates down to p > 1e-4 (configs/scale.yaml's: on mini at 4000 steps D put fewer
                                # than 4,850 voxels per frame above the default 0.01, so its ∼4850 row held fewer points)
experiment:
  out: runs/scale_angles_f10
  figure_frames: 2
  workers: 2
  seeds: [0]
  cfar_methods: [ca]            # the issue's baselines: the devkit's cube CA-CFAR and the polar CA-CFAR
  cfar_domains: [cube, polar]
  ungated_gt_column: true       # every method also against GT without the radar gate (issue 23, item 3)
  score_training_world: false   # scored on unseen worlds only
  runs:
    denserradar: {label: "DenserRadar (A)", table: both, coverage_row: true}  # + one point per native cell first
    # D keeps A's gap of 10 frames around the held-out blocks (its own GT window is 0): without it D trains on more
    # frames than A (1,640 to 1,420 on the 34-sequence world; benchmarks/scale.md, "Two things the first run got wrong")
    single_frame_gt: {label: "D: single-frame GT", gt: single, train: {data: {gap_frames: 10}}}
    # a second seed of each (the study's denserradar_s1 / single_frame_gt_s1): A against D needs a spread
    denserradar_s1: {label: "DenserRadar (A)", table: both, coverage_row: true, seeds: [1]}
    single_frame_gt_s1: {label: "D: single-frame GT", gt: single, seeds: [1], train: {data: {gap_frames: 10}}}
    # A trained 2,000 steps (seed 0): do the fine grid's ratios to CFAR grow with steps as mini's did?
    a_f10_s2000: {label: "A, 10 seq, 2000 st", table: both, train: {steps: 2000}}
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
