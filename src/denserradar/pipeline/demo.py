"""``denserradar demo``: the whole method on a small built-in simulated world, on a laptop CPU.

Simulate a few ``mini`` sequences → dense (t = 10) and single-frame GT → train a small DenserRadar and
RPD-Net → CA-/OS-CFAR → evaluate everything at point budgets scaled to the mini grid → a Table II-style
comparison, RPCD–RPCA curves and a BEV figure in ``OUT/results/comparison``. Every step is cached in
``OUT`` and reused on rerun.
"""

from __future__ import annotations

from pathlib import Path

from denserradar.config import deep_merge
from denserradar.pipeline.config import RunSpec, load_experiment_config

# Sized for a 2-core CPU: the full demo in well under 10 minutes, --quick in under 2.
# λ_F = 20 instead of the paper's 700: on this small grid the focal term at 700 outweighs the Dice term
# by 2-10x and DenserRadar loses RPCD at the smallest budgets; 20 was the best of 700/100/20/5
# (benchmarks/model.md, "Loss balance"). configs/mini.yaml holds the same settings for the CLI.
DEMO = {
    "synth": {"preset": "mini", "sequences": 3, "frames": 60, "seed": 7},
    "gt": {"window": 10},
    "model": {"loss": {"focal_weight": 20.0}},
    "train": {"steps": 240, "batch_size": 2, "lr": 2e-3, "val_every": 0, "checkpoint_every": 120,
              "log_every": 20, "tensorboard": False},
    "experiment": {"figure_frames": 2, "workers": 2},
}
QUICK = {
    "synth": {"sequences": 2, "frames": 24},
    "gt": {"window": 3},
    "train": {"steps": 12, "batch_size": 2, "checkpoint_every": 12, "val_every": 0, "log_every": 4},
    "experiment": {"figure_frames": 1},
}


def demo_config(*, quick: bool = False, overrides: dict | None = None):
    """The demo's experiment config: DenserRadar (A) and RPD-Net, CA- and OS-CFAR, on simulated data."""
    data = deep_merge(DEMO, QUICK) if quick else dict(DEMO)
    if overrides:
        data = deep_merge(data, overrides)
    cfg = load_experiment_config(overrides=data)
    cfg.experiment.runs = {
        "denserradar": RunSpec(label="DenserRadar", table="both"),
        "rpdnet": RunSpec(label="RPD-Net", model={"name": "rpdnet"}, gt="single_native", table="comparison",
                          train={"steps": max(1, cfg.train.steps // 2)}),
    }
    return cfg


def run_demo(out: str | Path = "demo_out", *, quick: bool = False, overrides: dict | None = None):
    from denserradar.pipeline.runner import run_protocol

    cfg = demo_config(quick=quick, overrides=overrides)
    cfg.experiment.out = Path(out)
    return run_protocol(cfg, out=Path(out))
