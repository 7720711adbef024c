"""The front door: `denserradar demo --quick` end to end, and the experiment config."""

from pathlib import Path

import pytest
import yaml

from denserradar.config import ConfigError
from denserradar.pipeline.config import load_experiment_config
from denserradar.pipeline.demo import DEMO, demo_config
from denserradar.pipeline.runner import gt_variants, run_config

REPO = Path(__file__).resolve().parents[1]


def test_paper_config_validates_and_plans_every_run():
    cfg = load_experiment_config(REPO / "configs" / "paper.yaml")
    assert set(cfg.experiment.runs) == {"denserradar", "no_attention", "focal_last", "single_frame_gt", "rpdnet"}
    assert cfg.gt.window == 10 and cfg.model.widths == [64, 128, 256, 512]
    assert cfg.train.data.split == "paper" and cfg.model.loss.focal_weight == 700
    variants = gt_variants(cfg)
    assert (variants["single"].window, variants["single"].factor) == (0, 2)
    assert (variants["single_native"].window, variants["single_native"].factor) == (0, 1)
    assert cfg.experiment.runs["no_attention"].model == {"attention": "none"}
    assert cfg.experiment.cfar_domains == ["cube", "polar"]  # the devkit's cube CFAR = the paper's baselines
    # the paper's first five sequences restrict training (and GT, detect, CFAR) of every run
    assert cfg.experiment.sequences == ["1", "2", "3", "4", "5"]
    rc = run_config(cfg, cfg.experiment.runs["no_attention"])
    assert rc["train"]["data"]["sequences"] == ["1", "2", "3", "4", "5"] and rc["model"]["attention"] == "none"


def test_experiment_config_rejects_unknown_keys(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("experiment:\n  nproc_per_nod: 2\n")
    with pytest.raises(ConfigError, match="nproc_per_nod"):
        load_experiment_config(bad)
    bad.write_text("experiment:\n  runs:\n    a: {label: A, gt: triple}\n")
    with pytest.raises(ConfigError, match="gt"):
        load_experiment_config(bad)


def test_mini_config_file_matches_the_demo():
    mini = yaml.safe_load((REPO / "configs" / "mini.yaml").read_text())
    assert mini["train"] == DEMO["train"] and mini["model"] == DEMO["model"]
    cfg = demo_config()
    assert set(cfg.experiment.runs) == {"denserradar", "rpdnet"} and cfg.synth.preset == "mini"


@pytest.mark.slow
def test_demo_quick_end_to_end(tmp_path):
    from denserradar.pipeline.demo import run_demo

    res = run_demo(tmp_path / "demo", quick=True)
    out = tmp_path / "demo"
    table = (out / "results" / "comparison" / "table.md").read_text()
    for method in ("DenserRadar", "RPD-Net", "CA-CFAR", "OS-CFAR", "CA-CFAR (polar)"):
        assert method in table
    assert list((out / "results" / "comparison").rglob("*.png")), "figures written"
    summary = (out / "summary.md").read_text()
    assert "Table II" in summary and "Step timings" in summary
    assert set(res.comparison.methods) == {"DenserRadar", "RPD-Net", "CA-CFAR", "OS-CFAR", "CA-CFAR (polar)",
                                           "OS-CFAR (polar)"}
    # A rerun reuses every cached step.
    again = run_demo(out, quick=True)
    assert again.timings["train denserradar"] < res.timings["train denserradar"]


@pytest.mark.slow
def test_experiment_end_to_end_writes_both_tables(tmp_path):
    """A tiny protocol: two ablation runs + one CFAR -> Table II and Table III."""
    from denserradar.pipeline.runner import run_protocol

    cfg_path = tmp_path / "tiny.yaml"
    cfg_path.write_text(
        "synth: {preset: mini, sequences: 2, frames: 14, seed: 5}\n"
        "gt: {window: 1}\n"
        "train: {steps: 2, batch_size: 1, val_every: 0, checkpoint_every: 2, log_every: 1, tensorboard: false}\n"
        "experiment:\n"
        "  workers: 1\n  figure_frames: 0\n  cfar_methods: [ca]\n"
        "  runs:\n"
        "    a: {label: A, table: both}\n"
        "    b: {label: 'B: no attention', model: {attention: none}}\n")
    cfg = load_experiment_config(cfg_path)
    assert set(cfg.experiment.runs) == {"a", "b"}  # a YAML `runs` replaces the default five
    res = run_protocol(cfg, out=tmp_path / "exp", quiet=True)
    comparison = (tmp_path / "exp" / "results" / "comparison" / "table.md").read_text()
    ablation = (tmp_path / "exp" / "results" / "ablation" / "table.md").read_text()
    assert "A" in comparison and "CA-CFAR" in comparison and "no attention" not in comparison
    assert "B: no attention" in ablation and "CA-CFAR" not in ablation
    assert "Table III" in (tmp_path / "exp" / "summary.md").read_text()
    assert res.ablation is not None
    # A changed run config never reuses the old checkpoint silently.
    cfg.experiment.runs["b"] = cfg.experiment.runs["b"].model_copy(update={"train": {"lr": 0.5}})
    with pytest.raises(ConfigError, match="another config"):
        run_protocol(cfg, out=tmp_path / "exp", quiet=True)
