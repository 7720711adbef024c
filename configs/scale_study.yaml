# The whole scale study (issue 23): configs/scale.yaml's world, GT, test worlds and recipe, with every
# point of the learning curves as a run (training frames = sequences 1-3 / 1-10 / all 34 of the world,
# 120 / ~400 / 1,420 training frames; steps 120 / 960 / 4,000; A = dense stitched GT, D = single-frame
# GT), then RPD-Net at the largest point and the small world at 4000 steps (stage 3), a second seed, B and C at the largest point
# (stage 4). It shares configs/scale.yaml's --out: the world, the GT and scale.yaml's two runs are reused, not rebuilt.
#   python benchmarks/scale_study.py run --out runs/scale --stage 2     # stages 1-2 (~70 + ~40 min)
#   python benchmarks/scale_study.py report --out runs/scale            # tables + figures (benchmarks/scale.md)
# or everything at once (~5 h on the idle 2-core CPU; resumes after a kill):
#   denserradar experiment --config configs/scale_study.yaml --out runs/scale
# Everything above `experiment.runs` must equal configs/scale.yaml (tests/test_scale_configs.py).
synth:
  preset: mini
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
    elevation_rows: [2, 14]     # the rows inside the simulated OS2-64's ±11.25° (pipeline/demo.py)
  detect:
    min_score: 1.0e-4           # candidates down to p > 1e-4: at 4000 steps D put fewer than 4,850 voxels per
                                # frame above the default 0.01 (3,575-4,513 per world), so its ∼4850 row held fewer points
experiment:
  out: runs/scale
  figure_frames: 2
  workers: 2
  seeds: [0]
  cfar_methods: [ca]            # the issue's baselines: the devkit's cube CA-CFAR and the polar CA-CFAR
  cfar_domains: [cube, polar]
  ungated_gt_column: true       # every method also against GT without the radar gate (issue 23, item 3)
  score_training_world: false   # scored on unseen worlds only
  runs:
    # stage 1 = configs/scale.yaml: the largest point, A and D, seed 0
    denserradar: {label: "DenserRadar (A)", table: both, coverage_row: true}  # + one point per native cell first
    # D keeps A's gap of 10 frames around the held-out blocks (its own GT window is 0): without it D trained on
    # 1,640 frames to A's 1,420 (benchmarks/scale.md, "Two things the first run got wrong"); RPD-Net likewise
    single_frame_gt: {label: "D: single-frame GT", gt: single, train: {data: {gap_frames: 10}}}
    # stage 2: the learning curves (frames x steps), A and D at every point, seed 0
    a_f34_s960: {label: "A, 34 seq, 960 st", train: {steps: 960}}
    d_f34_s960: {label: "D, 34 seq, 960 st", gt: single, train: {steps: 960, data: {gap_frames: 10}}}
    a_f3_s960: {label: "A, 3 seq, 960 st", train: {steps: 960, data: {sequences: ["1", "2", "3"]}}}
    d_f3_s960: {label: "D, 3 seq, 960 st", gt: single, train: {steps: 960, data: {gap_frames: 10, sequences: ["1", "2", "3"]}}}
    a_f3_s120: {label: "A, 3 seq, 120 st", train: {steps: 120, data: {sequences: ["1", "2", "3"]}}}
    d_f3_s120: {label: "D, 3 seq, 120 st", gt: single, train: {steps: 120, data: {gap_frames: 10, sequences: ["1", "2", "3"]}}}
    a_f34_s120: {label: "A, 34 seq, 120 st", train: {steps: 120}}
    d_f34_s120: {label: "D, 34 seq, 120 st", gt: single, train: {steps: 120, data: {gap_frames: 10}}}
    a_f10_s960: {label: "A, 10 seq, 960 st", train: {steps: 960, data: {sequences: ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10"]}}}
    d_f10_s960: {label: "D, 10 seq, 960 st", gt: single, train: {steps: 960, data: {gap_frames: 10, sequences: ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10"]}}}
    # stage 3: RPD-Net at the largest point (the same 4000 steps), then the small world trained long (A and D,
    # 3 sequences x 4000 steps)
    rpdnet: {label: "RPD-Net", model: {name: rpdnet}, gt: single_native, table: comparison,
             train: {data: {gap_frames: 10}}}
    a_f3_s4000: {label: "A, 3 seq, 4000 st", train: {data: {sequences: ["1", "2", "3"]}}}
    d_f3_s4000: {label: "D, 3 seq, 4000 st", gt: single, train: {data: {gap_frames: 10, sequences: ["1", "2", "3"]}}}
    # stage 4: a second seed, B and C at the largest point; 10 sequences x 4000 steps
    denserradar_s1: {label: "DenserRadar (A)", table: both, coverage_row: true, seeds: [1]}
    single_frame_gt_s1: {label: "D: single-frame GT", gt: single, seeds: [1], train: {data: {gap_frames: 10}}}
    no_attention: {label: "B: no attention", model: {attention: none}}
    focal_last: {label: "C: focal at the end only", model: {loss: {kind: focal_last}}}
    a_f10_s4000: {label: "A, 10 seq, 4000 st", train: {data: {sequences: ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10"]}}}
    d_f10_s4000: {label: "D, 10 seq, 4000 st", gt: single, train: {data: {gap_frames: 10, sequences: ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10"]}}}
    # stage 5: a second seed of the 10-sequence, 960-step point, the twin of configs/scale_angles_f10.yaml's two seeds
    a_f10_s960_s1: {label: "A, 10 seq, 960 st", seeds: [1], train: {steps: 960, data: {sequences: ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10"]}}}
    d_f10_s960_s1: {label: "D, 10 seq, 960 st", gt: single, seeds: [1], train: {steps: 960, data: {gap_frames: 10, sequences: ["1", "2", "3", "4", "5", "6", "7", "8", "9", "10"]}}}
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
