"""``denserradar demo``: the whole method on a small built-in simulated world, on a laptop CPU.

Simulate a few ``mini`` sequences (clear, rain, heavy snow) → dense (t = 10) and single-frame GT → train a
small DenserRadar (three training seeds) and RPD-Net → the devkit's cube CA-CFAR (the paper's baseline) and
polar CA-/OS-CFAR (extra rows) → evaluate everything at point budgets scaled to the mini grid, on the training
world's held-out frames *and* on three worlds the models never saw (other streets in clear weather, rain and
heavy snow) → Table II-style comparisons (mean ± std over seeds), RPCD–RPCA curves and BEV figures in
``OUT/results/<world>/comparison``. Every step is cached in ``OUT`` and reused on rerun.
"""

from __future__ import annotations

from pathlib import Path

from denserradar.config import deep_merge
from denserradar.pipeline.config import RunSpec, load_experiment_config

# Sized for a 2-core CPU (the full demo within 12 minutes, --quick under 2). Three DenserRadar seeds (seeds tell
# a lead from noise) at 300 steps each: training length is the first lever at this size (issue 23, on the
# development worlds 101 / 202: 120 -> 480 -> 960 steps raise A's RPCD at every budget, benchmarks/scale.md and
# benchmarks/generative.md), and 300 is what fits the time; RPD-Net one seed at half the steps. The devkit's
# cube OS-CFAR is left out (its 0.8 s per frame bought the steps; it is the weakest row of every table, and
# every experiment config keeps it); cube CA-CFAR and both polar CFARs stay. The Table II column against the
# native-resolution GT is left to configs/ablation_mini.yaml and gate_check.yaml (it cost the demo 51 s: 12 min 30 s
# with it, 2026-12-25); `experiment.native_gt_column: true` in a --config adds it back.
# The training world mixes clear, rain and heavy snow (one 60-frame sequence each, issue 24), and the three
# unseen worlds (seeds 303, 313, 404, one sequence of 30 frames each) are reporting worlds: no recipe was chosen
# on them (development worlds: the training world, seed 7, and the scale study's 101 / 202).
# λ_F = 20 instead of the paper's 700: on this small grid the focal term at 700 outweighs the Dice term
# by 2-10x and DenserRadar loses RPCD at the smallest budgets; 20 was the best of 700/100/20/5
# (benchmarks/model.md, "Loss balance"). configs/mini.yaml holds the same settings for the CLI.
DEMO = {
    "synth": {"preset": "mini", "sequences": 3, "frames": 60, "seed": 7, "weather": "normal,rain,heavysnow"},
    "gt": {"window": 10},
    "model": {"loss": {"focal_weight": 20.0}},
    "train": {"steps": 300, "batch_size": 2, "lr": 2e-3, "val_every": 0, "checkpoint_every": 100,
              "log_every": 20, "tensorboard": False},
    "experiment": {"figure_frames": 2, "workers": 2, "seeds": [0, 1, 2], "cfar_domains": ["cube", "polar"],
                   "cfar_skip": ["os/cube"], "native_gt_column": False,
                   "test_worlds": {
                       "unseen_clear": {"label": "unseen streets (seed 303), clear",
                                        "synth": {"seed": 303, "sequences": 1, "frames": 30, "weather": "normal"}},
                       "unseen_rain": {"label": "unseen streets (seed 313), rain",
                                       "synth": {"seed": 313, "sequences": 1, "frames": 30, "weather": "rain"}},
                       "unseen_snow": {"label": "unseen streets (seed 404), heavy snow",
                                       "synth": {"seed": 404, "sequences": 1, "frames": 30,
                                                 "weather": "heavysnow"}}}},
}
QUICK = {
    "synth": {"sequences": 2, "frames": 24},
    "gt": {"window": 3},
    "train": {"steps": 12, "batch_size": 2, "checkpoint_every": 12, "val_every": 0, "log_every": 4},
    # the smoke version keeps the three unseen worlds but only the paper's (cube) CFAR rows and no native-GT
    # table: the cube OS-CFAR (~2 s per frame) and the extra GT dominated its time; one process, because
    # starting worker processes costs more than they save on worlds of a few frames (148 s -> 124 s wall)
    "experiment": {"figure_frames": 1, "seeds": [0], "cfar_domains": ["cube"], "cfar_skip": [],
                   "native_gt_column": False, "workers": 1,
                   "test_worlds": {"unseen_clear": {"synth": {"frames": 4}}, "unseen_rain": {"synth": {"frames": 4}},
                                   "unseen_snow": {"synth": {"frames": 4}}}},
}


def lidar_elevation_rows(cfg) -> tuple[int, int]:
    """The stored elevation rows of the simulated radar grid inside the simulated LiDAR's vertical view.

    A model trained on LiDAR GT gets no supervision in rows the LiDAR never sees: the mini grid spans
    ±16° and the OS2-64 ±11.25°, so 4 of its 16 rows held only unobserved cells, and a model free there
    put most of its points on the radar's ground-bounce ghosts below the road (issue 13). K-Radar's
    official code crops to 20 of 37 rows for the same reason (``configs/paper.yaml``).
    """
    from denserradar.geometry.grid import RadarGrid

    half = cfg.synth.lidar.vertical_fov_deg / 2
    return RadarGrid.preset(cfg.synth.preset).elevation_rows_within(-half, half)


def demo_config(*, quick: bool = False, overrides: dict | None = None, generative: bool = False):
    """The demo's experiment config: DenserRadar (A) and RPD-Net, CA- and OS-CFAR, on simulated data.

    Models train (and every method is scored, through ``eval.region``) on the elevation rows the
    simulated LiDAR sees (:func:`lidar_elevation_rows`) unless the overrides set
    ``train.data.elevation_rows``. ``generative``: also the flow-matching detector (``models/flowmatch.py``,
    K = 2 Euler steps, one seed at DenserRadar's steps; ``configs/generative.yaml`` compares them at 3 seeds)."""
    data = deep_merge(DEMO, QUICK) if quick else dict(DEMO)
    if overrides:
        data = deep_merge(data, overrides)
    cfg = load_experiment_config(overrides=data)
    if cfg.train.data.elevation_rows is None:
        rows = lidar_elevation_rows(cfg)
        cfg = load_experiment_config(overrides=deep_merge(data, {"train": {"data": {"elevation_rows": list(rows)}}}))
    cfg.experiment.runs = {
        "denserradar": RunSpec(label="DenserRadar", table="both", coverage_row=True),
        "rpdnet": RunSpec(label="RPD-Net", model={"name": "rpdnet"}, gt="single_native", table="comparison",
                          train={"steps": max(1, cfg.train.steps // 2)}, seeds=cfg.experiment.seeds[:1]),
    }
    if generative:
        cfg.experiment.runs["flowmatch"] = RunSpec(
            label="Flow matching (K = 2)", table="comparison", seeds=cfg.experiment.seeds[:1],
            model={"name": "flowmatch", "flowmatch": {"sampling_steps": 2, "samples": 1, "sampling_seed": 0}})
    return cfg


def run_demo(out: str | Path = "demo_out", *, quick: bool = False, overrides: dict | None = None,
             progress: bool | None = None, generative: bool = False):
    from denserradar.pipeline.runner import run_protocol

    cfg = demo_config(quick=quick, overrides=overrides, generative=generative)
    cfg.experiment.out = Path(out)
    return run_protocol(cfg, out=Path(out), progress=progress)
