"""Configuration of the end-to-end pipelines (``denserradar demo`` and ``denserradar experiment``).

An experiment config is the project config (sections ``synth``, ``gt``, ``cfar``, ``model``, ``train``,
``eval``) plus an ``experiment`` section naming the data, the runs and the methods. Each run of the
ablation table is a partial override of the ``model`` / ``train`` sections and names the GT it trains on.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

from pydantic import Field, model_validator

from denserradar.config import StrictModel, build_config_model, load_config


class RunSpec(StrictModel):
    """One trained model of the experiment (a row of Table II or III)."""

    label: str  # row label in the tables, e.g. "A", "B (no attention)"
    model: dict = Field(default_factory=dict)  # partial override of the `model` section
    train: dict = Field(default_factory=dict)  # partial override of the `train` section
    gt: Literal["dense", "single", "single_native"] = "dense"  # which GT it is supervised by
    table: Literal["comparison", "ablation", "both"] = "ablation"


def default_runs() -> dict[str, RunSpec]:
    """The paper's rows: A (full), B (no cross-attention), C (focal at the end only), D (single-frame GT),
    and RPD-Net (native grid, single-frame GT)."""
    return {
        "denserradar": RunSpec(label="DenserRadar (A)", table="both"),
        "no_attention": RunSpec(label="B: no attention", model={"attention": "none"}),
        "focal_last": RunSpec(label="C: focal at the end only", model={"loss": {"kind": "focal_last"}}),
        "single_frame_gt": RunSpec(label="D: single-frame GT", gt="single"),
        "rpdnet": RunSpec(label="RPD-Net", model={"name": "rpdnet"}, gt="single_native", table="comparison"),
    }


class ExperimentSection(StrictModel):
    data: Optional[Path] = None  # K-Radar-layout root; None = simulate one into `out/data` (synth section)
    out: Path = Path("runs/experiment")  # results folder (every step resumable inside it)
    sequences: Optional[list[str]] = None  # restrict every step (GT, training, detect, CFAR) to these sequences
    runs: dict[str, RunSpec] = Field(default_factory=default_runs)
    cfar_methods: list[Literal["ca", "os"]] = ["ca", "os"]
    # "cube" = the K-Radar devkit's Cartesian-cube CA-/OS-CFAR, the paper's baselines (rows "CA-CFAR",
    # "OS-CFAR"); "polar" = CFAR on the polar tensor, extra rows ("CA-CFAR (polar)", ...)
    cfar_domains: list[Literal["cube", "polar"]] = ["cube", "polar"]
    nproc_per_node: int = Field(1, ge=1)  # >1: training steps run under torchrun (DDP) with this many processes
    workers: int = Field(2, ge=1)  # processes for synth / GT / CFAR
    figure_frames: int = Field(2, ge=0)

    @model_validator(mode="after")
    def _runs(self):
        if not self.runs:
            raise ValueError("experiment.runs must name at least one run")
        if len(set(self.cfar_domains)) != len(self.cfar_domains):
            raise ValueError(f"experiment.cfar_domains repeats a domain: {self.cfar_domains}")
        return self


def cfar_method_name(method: str, domain: str) -> str:
    """The PRED_DIR name of a CFAR baseline (``ca_cfar`` for the paper's cube baselines, ``ca_cfar_polar``)."""
    return f"{method}_cfar" if domain == "cube" else f"{method}_cfar_{domain}"


def cfar_label(method: str, domain: str) -> str:
    """Its row label: ``CA-CFAR`` (the paper's cube CFAR) or ``CA-CFAR (polar)``."""
    return f"{method.upper()}-CFAR" if domain == "cube" else f"{method.upper()}-CFAR ({domain})"


def build_experiment_model():
    from pydantic import create_model

    base = build_config_model()
    return create_model("ExperimentConfig", __base__=base,
                        experiment=(ExperimentSection, Field(default_factory=ExperimentSection)))


def load_experiment_config(path: str | Path | None = None, overrides: dict | None = None):
    return load_config(build_experiment_model(), path, overrides)
