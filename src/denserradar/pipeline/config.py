"""The assembled project config, and the configuration of the end-to-end pipelines.

:class:`Config` composes every part's section (``synth``, ``gt``, ``cfar``, ``model``, ``train``,
``eval``, ``budgets``, ``odometry``); it lives here, above the parts, so that no part imports another part's config (a part's
command loads only its sections with :func:`denserradar.config.load_section`).

An experiment config (``denserradar demo`` and ``denserradar experiment``) is the project config plus
an ``experiment`` section naming the data, the runs and the methods. Each run of the ablation table is
a partial override of the ``model`` / ``train`` sections and names the GT it trains on.

Worlds: the runs train on one world (``experiment.data`` or the world simulated from ``synth``) and are
scored on its held-out frames (``score_training_world``) and on every ``experiment.test_worlds`` entry — a
separate dataset root (``data``) or a world simulated with its own ``synth`` overrides (seed, weather,
scene, ...). Every table names the world it was scored on.

Seeds: every learned run is trained once per ``experiment.seeds`` entry (``train.seed``; a run's own
``seeds`` override it); tables show mean ± std over seeds and mark a lead real only when it exceeds
the spread (:func:`denserradar.report.tables.real_lead`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

from pydantic import Field, model_validator

from denserradar.cfar.config import CFARConfig
from denserradar.config import StrictModel, load_config
from denserradar.geometry.budget import BudgetConfig
from denserradar.gt.config import GTConfig
from denserradar.metrics.config import EvalConfig
from denserradar.models.config import ModelConfig
from denserradar.odometry.config import OdometryConfig
from denserradar.synth.config import SynthConfig
from denserradar.train.config import TrainConfig


class Config(StrictModel):
    """The project config: one section per part (names listed in :data:`denserradar.config.SECTIONS`)."""

    synth: SynthConfig = Field(default_factory=SynthConfig)
    gt: GTConfig = Field(default_factory=GTConfig)
    cfar: CFARConfig = Field(default_factory=CFARConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    train: TrainConfig = Field(default_factory=TrainConfig)
    eval: EvalConfig = Field(default_factory=EvalConfig)
    budgets: BudgetConfig = Field(default_factory=BudgetConfig)
    odometry: OdometryConfig = Field(default_factory=OdometryConfig)


def load_project_config(path: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Defaults, then the YAML file at ``path``, then ``overrides`` (nested, e.g. from ``flag_overrides``)."""
    return load_config(Config, path, overrides)


class RunSpec(StrictModel):
    """One trained model of the experiment (a row of Table II or III)."""

    label: str  # row label in the tables, e.g. "A", "B (no attention)"; runs sharing one pool their seeds
    model: dict = Field(default_factory=dict)  # partial override of the `model` section
    train: dict = Field(default_factory=dict)  # partial override of the `train` section
    gt: Literal["dense", "single", "single_native"] = "dense"  # which GT it is supervised by
    table: Literal["comparison", "ablation", "both"] = "ablation"
    seeds: Optional[list[int]] = None  # training seeds of this run (None = experiment.seeds)
    # also score a coverage-aware extraction of its points as its own row ("<label> (coverage)": the best
    # point of every native radar cell first, then the rest by score; inference.extraction)
    coverage_row: bool = False


class TestWorld(StrictModel):
    """A world the models never trained on: a separate dataset root or a simulated world of its own."""

    label: str  # names the world in every table, e.g. "unseen streets (seed 101), clear"
    data: Optional[Path] = None  # K-Radar-layout root of a separate test dataset
    synth: dict = Field(default_factory=dict)  # overrides of the `synth` section (seed, weather, scene, ...)


def default_runs() -> dict[str, RunSpec]:
    """The paper's rows: A (full), B (no cross-attention), C (focal at the end only), D (single-frame GT),
    and RPD-Net (native grid, single-frame GT)."""
    return {
        "denserradar": RunSpec(label="DenserRadar (A)", table="both", coverage_row=True),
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
    # CFAR rows of the method x domain product left out, as "method/domain" (e.g. ["os/cube"]: the demo
    # leaves out the cube OS-CFAR, its costliest step, and keeps the polar one)
    cfar_skip: list[str] = Field(default_factory=list)
    seeds: list[int] = [0]  # training seeds of every learned run (mean ± std over them)
    # also score Table II against the dense GT on the radar's native grid (factor 1): how much of each
    # method's RPCD is grid geometry (a native-grid point lies within δd of up to 8 fine GT voxels)
    native_gt_column: bool = False
    # also score Table II against dense GT built without the radar-intensity gate (gt.gate: none): the gate
    # ranks GT cells by the radar tensor the detectors see, so this column shows what the gate does to
    # every method's score (results/<world>/comparison_ungated; issue 23)
    ungated_gt_column: bool = False
    score_training_world: bool = True  # also score the training world's held-out frames
    test_worlds: dict[str, TestWorld] = Field(default_factory=dict)  # name -> world (cross-world scores)
    nproc_per_node: int = Field(1, ge=1)  # >1: training steps run under torchrun (DDP) with this many processes
    workers: int = Field(2, ge=1)  # processes for synth / GT / CFAR
    figure_frames: int = Field(2, ge=0)

    def cfar_rows(self) -> list[tuple[str, str]]:
        """``(method, domain)`` of every CFAR row, domain-major, without ``cfar_skip``."""
        return [(m, d) for d in self.cfar_domains for m in self.cfar_methods if f"{m}/{d}" not in self.cfar_skip]

    @model_validator(mode="after")
    def _runs(self):
        if not self.runs:
            raise ValueError("experiment.runs must name at least one run")
        if len(set(self.cfar_domains)) != len(self.cfar_domains):
            raise ValueError(f"experiment.cfar_domains repeats a domain: {self.cfar_domains}")
        product = {f"{m}/{d}" for d in self.cfar_domains for m in self.cfar_methods}
        unknown = [s for s in self.cfar_skip if s not in product]
        if unknown:
            raise ValueError(f"experiment.cfar_skip: {unknown} not among the CFAR rows {sorted(product)} "
                             "(\"method/domain\" of cfar_methods x cfar_domains)")
        for name, seeds in [("experiment", self.seeds)] + [(f"run {k}", r.seeds) for k, r in self.runs.items()
                                                             if r.seeds is not None]:
            if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
                raise ValueError(f"{name}: seeds must be a non-empty list of distinct integers >= 0, got {seeds}")
        # runs that share a label are one table row: the same run at more seeds (a study adds a seed to a
        # finished run without retraining it). They must agree on everything but their seeds.
        by_label: dict[str, tuple[str, RunSpec]] = {}
        for key, r in self.runs.items():
            if r.label not in by_label:
                by_label[r.label] = (key, r)
                continue
            first_key, first = by_label[r.label]
            a = first.model_dump(exclude={"seeds"}, mode="json")
            b = r.model_dump(exclude={"seeds"}, mode="json")
            a["train"], b["train"] = ({k: v for k, v in d["train"].items() if k != "seed"} for d in (a, b))
            if a != b:
                raise ValueError(f"runs {first_key!r} and {key!r} share the label {r.label!r} but differ in "
                                 "more than their seeds: give them different labels")
            seeds_a, seeds_b = set(first.seeds or self.seeds), set(r.seeds or self.seeds)
            if seeds_a & seeds_b:
                raise ValueError(f"runs {first_key!r} and {key!r} share the label {r.label!r} and the seeds "
                                 f"{sorted(seeds_a & seeds_b)}: a row's seeds must be distinct")
        for name, w in self.test_worlds.items():
            if name == TRAINING_WORLD or not name.replace("_", "").replace("-", "").isalnum():
                raise ValueError(f"test world name {name!r}: use letters, digits, - and _ (not {TRAINING_WORLD!r})")
            if w.data is not None and w.synth:
                raise ValueError(f"test world {name!r}: give data or synth overrides, not both")
            if w.data is None and not w.synth:
                raise ValueError(f"test world {name!r}: without data or synth overrides it is the training world")
        if not self.score_training_world and not self.test_worlds:
            raise ValueError("score_training_world is false and there are no test_worlds: nothing to score")
        return self


TRAINING_WORLD = "train"  # the world name of the training world's held-out frames


def run_seeds(exp: ExperimentSection, run: RunSpec) -> list[int]:
    return list(run.seeds if run.seeds is not None else exp.seeds)


def check_worlds(cfg) -> None:
    """Cross-world checks that need the whole config: a simulated test world must be a valid ``synth``
    section and must differ from the training world (else it is no unseen world); a test dataset root
    must not be the training data."""
    from denserradar.config import ConfigError, deep_merge
    from denserradar.synth.config import SynthConfig

    exp = cfg.experiment
    base = cfg.synth.model_dump(mode="json")
    for name, w in exp.test_worlds.items():
        if w.data is not None:
            if exp.data is not None and Path(w.data).resolve() == Path(exp.data).resolve():
                raise ConfigError(f"test world {name!r}: its data is the training data ({w.data})")
            continue
        if exp.data is not None:
            continue  # simulated test worlds beside a real training set are fine (a synthetic check)
        try:
            merged = SynthConfig.model_validate(deep_merge(base, w.synth))
        except ValueError as exc:
            raise ConfigError(f"test world {name!r}: invalid synth overrides: {exc}") from exc
        try:
            merged.check_weather()
        except ValueError as exc:
            raise ConfigError(f"test world {name!r}: {exc}") from None
        if merged.model_dump(mode="json") == base:
            raise ConfigError(f"test world {name!r}: its synth overrides leave the training world unchanged")
        if merged.seed == cfg.synth.seed:
            raise ConfigError(f"test world {name!r}: same synth.seed ({merged.seed}) as the training world, so the "
                              "same streets; give it a seed of its own")


def check_runs(cfg) -> None:
    """Every run's ``model`` and ``train`` sections (the base ones with its overrides) must be valid and its
    ``model.name`` registered, so a typo in a run's overrides is refused by ``experiment --check`` and before
    any step runs, not when that run's training starts."""
    from denserradar.config import ConfigError, deep_merge
    from denserradar.models.config import ModelConfig
    from denserradar.models.registry import TASKS
    from denserradar.train.config import TrainConfig

    base = cfg.model_dump(mode="json")
    for name, run in cfg.experiment.runs.items():
        for section, model_cls, overrides in (("model", ModelConfig, run.model), ("train", TrainConfig, run.train)):
            try:
                merged = model_cls.model_validate(deep_merge(base[section], overrides))
            except ValueError as exc:
                problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()) \
                    if hasattr(exc, "errors") else str(exc)
                raise ConfigError(f"run {name!r}: invalid {section} overrides: {problems}") from exc
            if section == "model" and merged.name not in TASKS:
                raise ConfigError(f"run {name!r}: unknown model {merged.name!r}; choose one of {sorted(TASKS)}")


def world_synth(cfg, world: TestWorld):
    """The ``synth`` section of a simulated test world."""
    from denserradar.config import deep_merge
    from denserradar.synth.config import SynthConfig

    return SynthConfig.model_validate(deep_merge(cfg.synth.model_dump(mode="json"), world.synth))


def cfar_method_name(method: str, domain: str) -> str:
    """The PRED_DIR name of a CFAR baseline (``ca_cfar`` for the paper's cube baselines, ``ca_cfar_polar``)."""
    return f"{method}_cfar" if domain == "cube" else f"{method}_cfar_{domain}"


def cfar_label(method: str, domain: str) -> str:
    """Its row label: ``CA-CFAR`` (the paper's cube CFAR) or ``CA-CFAR (polar)``."""
    return f"{method.upper()}-CFAR" if domain == "cube" else f"{method.upper()}-CFAR ({domain})"


class ExperimentConfig(Config):
    """The project config plus the ``experiment`` section."""

    experiment: ExperimentSection = Field(default_factory=ExperimentSection)


def load_experiment_config(path: str | Path | None = None, overrides: dict | None = None) -> ExperimentConfig:
    cfg = load_config(ExperimentConfig, path, overrides)
    check_worlds(cfg)
    check_runs(cfg)
    return cfg
