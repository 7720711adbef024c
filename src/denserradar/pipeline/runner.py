"""The paper's protocol as named, resumable steps: simulate → ground truth → train every run → detect →
CFAR baselines → evaluation at fixed point budgets → radar odometry → summary (Table II / III + figures).

``denserradar demo`` and ``denserradar experiment`` both run :func:`run_protocol`, which is
``Protocol(cfg, out=OUT).run()``; the demo only differs by its built-in configuration (a small simulated
world, two learned methods, short training). Each step is a public method of :class:`Protocol` that reads
what the earlier steps left in ``OUT``, so one step can run alone once those exist (in a notebook)::

    exp = Protocol(load_experiment_config("configs/gate_check.yaml"), out="demo_out")
    exp.evaluate()     # scores the detections and CFAR clouds already in demo_out/pred
    exp.summary()

Layout of ``OUT`` (every step skips what is already complete, so a rerun resumes)::

    OUT/config.yaml            resolved config (+ hash)
    OUT/data/                  simulated dataset (when experiment.data is not given)
    OUT/gt/dense|single|single_native|dense_native|dense_ungated/
    OUT/worlds/<world>/data|gt/dense|gt/dense_native|gt/dense_ungated/   simulated test worlds
                               (experiment.test_worlds) and their GT
    OUT/cache/                 the radar cache shared by every run and world
    OUT/runs/<run>[__s<seed>]/ checkpoints, logs (one folder per training seed when there are several)
    OUT/pred/<world>/<method>/ point clouds of every method on every world (contract format)
    OUT/results/<world>/comparison/   Table II (methods × budgets; table_seeds.md: mean ± std over seeds
                                      and the leads), curves, BEV figures
    OUT/results/<world>/comparison_native/   Table II against the native-resolution GT (native_gt_column)
    OUT/results/<world>/comparison_ungated/  Table II against GT without the radar gate (ungated_gt_column)
    OUT/results/<world>/ablation/     Table III
    OUT/results/<world>/odometry/     the radar odometry block (pipeline/odometry.py)
    OUT/summary.md             every world's tables and the step timings

``<world>`` is ``train`` (the training world's held-out frames) or a test world's name.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from denserradar.config import config_hash, deep_merge
from denserradar.console import console as make_console
from denserradar.console import quiet as global_quiet
from denserradar.io.atomic import save_config
from denserradar.errors import ConfigError


@dataclass
class ProtocolResult:
    out: Path
    config_hash: str = ""
    comparison: object | None = None  # EvalResult of Table II
    ablation: object | None = None  # EvalResult of Table III
    timings: dict[str, float] = field(default_factory=dict)
    tables: dict[str, str] = field(default_factory=dict)
    results: dict[tuple[str, str], object] = field(default_factory=dict)  # (world, table) -> EvalResult
    worlds: dict[str, str] = field(default_factory=dict)  # world name -> label


@contextlib.contextmanager
def _step(console, name: str, timings: dict[str, float]):
    """Announce a step on ``console``, time it into ``timings`` and confirm it when it succeeds."""
    console.rule(f"[bold]{name}")
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = time.perf_counter() - t0
    console.print(f"[green]✓[/] {name} ({timings[name]:.1f} s)")


UNGATED_GATE = "none"  # gt.gate of the ungated GT (experiment.ungated_gt_column)


def gt_variants(cfg) -> dict[str, object]:
    """The GT configs the runs need: ``dense`` (window t, factor 2), ``single`` (t = 0, factor 2: ablation D),
    ``single_native`` (t = 0, factor 1: RPD-Net's supervision on the radar's native grid), with
    ``experiment.native_gt_column`` ``dense_native`` (window t, factor 1: the native-resolution GT that
    Table II's extra RPCD column is scored against), and with ``experiment.ungated_gt_column``
    ``dense_ungated`` (window t, factor 2, ``gt.gate: none``: GT whose cells are not ranked by the radar
    tensor the detectors see, the column that checks the gate)."""
    need = {"dense"} | {r.gt for r in cfg.experiment.runs.values()}
    variants = {"dense": cfg.gt}
    if cfg.experiment.native_gt_column:
        variants["dense_native"] = cfg.gt.model_copy(update={"factor": 1})
    if cfg.experiment.ungated_gt_column:
        variants["dense_ungated"] = cfg.gt.model_copy(update={"gate": UNGATED_GATE})
    if "single" in need:
        variants["single"] = cfg.gt.model_copy(update={"window": 0})
    if "single_native" in need:
        variants["single_native"] = cfg.gt.model_copy(update={"window": 0, "factor": 1})
    return variants


def run_config(cfg, run) -> dict:
    """The project config of one run: the base sections with the run's partial overrides.

    Every run of an experiment trains on the same frames: the blocks split drops the training frames within
    ``max(train.data.gap_frames, the GT's window)`` of a validation frame, so a run on single-frame GT
    (window 0) would keep the frames that the dense-GT runs lose to their ±``gt.window`` gap (220 of 1,640 in
    ``configs/scale.yaml``). Where such a run leaves ``gap_frames`` unset it gets ``gt.window``, the dense
    runs' gap (their own config, and hash, stay as they were); an explicit ``gap_frames`` is kept.
    """
    base = cfg.model_dump(mode="json")
    merged = {"model": deep_merge(base["model"], run.model), "train": deep_merge(base["train"], run.train)}
    if cfg.experiment.sequences is not None:
        merged["train"]["data"]["sequences"] = list(cfg.experiment.sequences)
    if run.gt != "dense" and merged["train"]["data"].get("gap_frames") is None:
        merged["train"]["data"]["gap_frames"] = int(cfg.gt.window)
    return merged


@dataclass
class World:
    """One world the methods are scored on."""

    name: str  # "train" or a test world's name
    label: str  # how the tables name it
    data: Path
    frames: str  # detect's frame selection: "auto" (held-out frames) or "all" (an unseen world)
    gt: dict[str, Path] = field(default_factory=dict)  # GT variant its tables are scored against -> folder
    preds: dict[str, Path] = field(default_factory=dict)  # method -> PRED_DIR


@dataclass(frozen=True)
class LearnedMethod:
    """One trained model: a run of the experiment at one training seed."""

    run_name: str  # its key in experiment.runs
    run: object  # the RunSpec
    seed: int
    name: str  # method (and run folder) name: the run's name, + __s<seed> when the run has several seeds
    coverage: str | None  # method name of its coverage-extraction row (RunSpec.coverage_row), else None


@dataclass(frozen=True)
class ScoredTable:
    """One table the evaluation writes per world: ``results/<world>/<folder>``."""

    folder: str
    title: str  # caption of its table_seeds.md
    heading: str  # its heading in summary.md
    gt: str  # the GT variant it is scored against
    rows: tuple[str, ...]  # row labels


def scored_tables(cfg) -> list[ScoredTable]:
    """The tables the evaluation writes per world, in order: Table II (``comparison``, against the dense GT),
    with ``experiment.native_gt_column`` / ``ungated_gt_column`` the same rows against the native-resolution
    GT / the GT without the radar gate, and Table III (``ablation``) when more than one run is in it."""
    from denserradar.pipeline.config import cfar_label

    exp = cfg.experiment
    comparison = [r.label for r in exp.runs.values() if r.table in ("comparison", "both")]
    comparison += [f"{r.label} (coverage)" for r in exp.runs.values()
                   if r.coverage_row and r.table in ("comparison", "both")]
    comparison += [cfar_label(m, d) for m, d in exp.cfar_rows()]
    ablation = [r.label for r in exp.runs.values() if r.table in ("ablation", "both")]
    comparison = list(dict.fromkeys(comparison))  # runs sharing a label are one row
    ablation = list(dict.fromkeys(ablation))
    tables = [ScoredTable("comparison", "Table II — comparison", "Table II — comparison (RPCD/RPCA)", "dense",
                          tuple(comparison))]
    if exp.native_gt_column:
        tables.append(ScoredTable("comparison_native", "Table II against native-resolution GT (factor 1)",
                                  "Table II against native-resolution GT", "dense_native", tuple(comparison)))
    if exp.ungated_gt_column:
        tables.append(ScoredTable("comparison_ungated", f"Table II against GT without the radar gate (gt.gate: "
                                  f"{UNGATED_GATE})", "Table II against GT without the radar gate", "dense_ungated",
                                  tuple(comparison)))
    if len(ablation) > 1:
        tables.append(ScoredTable("ablation", "Table III — ablation", "Table III — ablation", "dense",
                                  tuple(ablation)))
    return tables


def _method_name(name: str, seed: int, seeds: list[int]) -> str:
    return name if len(seeds) == 1 else f"{name}__s{seed}"


class Protocol:
    """The protocol of one experiment config in its results folder ``out``, as named steps.

    :meth:`run` calls :meth:`simulate`, :meth:`ground_truth`, :meth:`train`, :meth:`detect`, :meth:`cfar`,
    :meth:`evaluate`, :meth:`odometry` and :meth:`summary` in that order. Each step announces and times its
    parts (``timings``), reads only what the earlier steps wrote into ``out`` and skips what is already
    complete there (the batch commands resume frame by frame; a finished checkpoint is reused when it
    was trained with the same config), so a rerun after a kill picks up where it stopped, and one step can
    be run alone once the earlier ones are on disk.

    ``quiet``: no step announcements, progress bars or training summaries (on stderr/stdout); ``None``
    follows the global ``--quiet`` (:mod:`denserradar.console`, the console every command prints with).
    ``progress``: the steps' progress bars (never when quiet); ``None``: unless quiet.
    Creating it writes the resolved config into ``out/config.yaml``.
    """

    def __init__(self, cfg, *, out: str | Path | None = None, quiet: bool | None = None,
                 progress: bool | None = None):
        from denserradar.pipeline.config import TRAINING_WORLD, run_seeds, world_synth

        self.cfg = cfg
        exp = self.exp = cfg.experiment
        self.quiet = global_quiet() if quiet is None else (quiet or global_quiet())
        self.bars = not self.quiet if progress is None else (progress and not self.quiet)
        self.console = make_console(stderr=True, silent=self.quiet)
        self.out = Path(out if out is not None else exp.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.result = ProtocolResult(out=self.out, config_hash=save_config(cfg, self.out))
        self.timings = self.result.timings
        # one radar cache for every run and world (its key hashes the source and the crop)
        self.cache_dir = self.out / "cache"
        self.data = self.out / "data" if exp.data is None else Path(exp.data)
        self.gt_configs = gt_variants(cfg)
        self.gt_dirs = {variant: self.out / "gt" / variant for variant in self.gt_configs}

        # learned methods (every run x seed), and the method names (one per seed) of every table row's label
        self.learned: list[LearnedMethod] = []
        self.methods_of: dict[str, list[str]] = {}
        self.seed_of: dict[str, int] = {}  # learned method name -> its training seed
        for name, run in exp.runs.items():
            seeds = run_seeds(exp, run)
            self.methods_of.setdefault(run.label, [])  # runs sharing a label are one row (their seeds pooled)
            if run.coverage_row:
                self.methods_of.setdefault(f"{run.label} (coverage)", [])
            for seed in seeds:
                coverage = _method_name(f"{name}_coverage", seed, seeds) if run.coverage_row else None
                self.learned.append(LearnedMethod(name, run, seed, _method_name(name, seed, seeds), coverage))
                self.methods_of[run.label].append(self.learned[-1].name)
                self.seed_of[self.learned[-1].name] = int(seed)
                if coverage is not None:
                    self.methods_of[f"{run.label} (coverage)"].append(coverage)
                    self.seed_of[coverage] = int(seed)
        from denserradar.pipeline.config import cfar_label, cfar_method_name

        self.cfar_names = [cfar_method_name(m, d) for m, d in exp.cfar_rows()]
        self.cfar_labels = {cfar_label(m, d) for m, d in exp.cfar_rows()}  # deterministic rows
        for method, domain in exp.cfar_rows():
            self.methods_of[cfar_label(method, domain)] = [cfar_method_name(method, domain)]
        self.tables = scored_tables(cfg)

        # the worlds scored, with the folders of their GT and of every method's clouds
        where = f"simulated, seed {cfg.synth.seed}, {cfg.synth.weather}" if exp.data is None else str(self.data)
        self.worlds: list[World] = []
        if exp.score_training_world:
            self.worlds.append(World(TRAINING_WORLD, f"training world, held-out frames ({where})", self.data, "auto",
                                     gt={v: self.gt_dirs[v] for v in self._scoring_gt()}))
        self._world_synth: dict[str, object] = {}  # simulated test world -> its synth section
        for name, w in exp.test_worlds.items():
            wdata = Path(w.data) if w.data is not None else self.out / "worlds" / name / "data"
            if w.data is None:
                self._world_synth[name] = world_synth(cfg, w)
            self.worlds.append(World(name, w.label, wdata, "all",
                                     gt={v: self.out / "worlds" / name / "gt" / v for v in self._scoring_gt()}))
        every = [m.name for m in self.learned] + [m.coverage for m in self.learned if m.coverage] + self.cfar_names
        for w in self.worlds:
            w.preds = {m: self.out / "pred" / w.name / m for m in every}
        self._checkpoints: dict[str, dict] = {}  # method -> its loaded checkpoint, held until detect is done
        self._data_fingerprint: dict[str, str] | None = None  # of the training data, read once when needed
        self._split_text: str | None = None

    # ------------------------------------------------------------------ the steps, in order
    def run(self) -> ProtocolResult:
        """Run (or resume) every step; returns the tables, results and timings."""
        self.simulate()
        self.ground_truth()
        self.train()
        self.detect()
        self.cfar()
        self.evaluate()
        self.odometry()
        self.summary()
        return self.result

    def simulate(self) -> None:
        """Simulate the training world (when ``experiment.data`` is not given) and every simulated test world."""
        if self.exp.data is None:
            with self._step("simulate the world"):
                _simulate(self.cfg.synth, self.data, workers=self.exp.workers)
        for w in self.worlds:
            if w.name in self._world_synth:
                with self._step(f"simulate test world {w.name}"):
                    _simulate(self._world_synth[w.name], w.data, workers=self.exp.workers)

    def ground_truth(self) -> None:
        """Every GT variant of the training world (:func:`gt_variants`) and the scoring GT of every test world."""
        from denserradar.gt.runner import run_gt
        from denserradar.pipeline.config import TRAINING_WORLD

        workers, bars = self.exp.workers, self.bars
        # the training world needs the GT its runs learn from, and the scoring GT only when it is scored
        train_needs = {m.run.gt for m in self.learned} | ({"dense"} | set(self._scoring_gt())
                                                          if self.exp.score_training_world else set())
        for variant, gcfg in self.gt_configs.items():
            if variant not in train_needs:
                continue
            with self._step(f"ground truth: {variant} (window {gcfg.window}, factor {gcfg.factor})"):
                # the protocol owns its step folders: one written with another config is rebuilt (overwrite
                # removes only what `gt` wrote there), as a cache keyed by its config would be
                run_gt(gcfg, self.data, self.gt_dirs[variant], workers=workers, save_stitched=False,
                       sequences=self.exp.sequences, progress=bars, overwrite=True)
        names = {"dense": "ground truth of test world {w} (window {window})",
                 "dense_native": "native-resolution ground truth of test world {w}",
                 "dense_ungated": "ground truth without the radar gate of test world {w}"}
        for w in self.worlds:
            if w.name == TRAINING_WORLD:
                continue
            for variant, folder in w.gt.items():
                with self._step(names[variant].format(w=w.name, window=self.cfg.gt.window)):
                    run_gt(self.gt_configs[variant], w.data, folder, workers=workers, save_stitched=False,
                           progress=bars, overwrite=True)

    def train(self) -> None:
        """Train every run at every seed (a finished run of the same config is reused)."""
        for m in self.learned:
            with self._step(f"train {m.name}"):
                self._train(m)

    def detect(self) -> None:
        """Every learned method's clouds on every world (and its coverage-extraction row's)."""
        from denserradar.io.axes import find_grid
        from denserradar.pipeline.config import TRAINING_WORLD, load_project_config
        from denserradar.inference.detect import detect
        from denserradar.inference.extraction import write_coverage_predictions

        for m in self.learned:
            path, ckpt = self._checkpoint_path(m), self.checkpoint(m)
            # read out with this experiment's train.detect (not hashed: a reused run gets today's settings)
            run_detect = load_project_config(overrides=run_config(self.cfg, m.run)).train.detect
            for w in self.worlds:
                with self._step(f"detect {m.name} on {w.name}"):
                    detect(path, w.data, w.preds[m.name], frames=w.frames,
                           sequences=self.exp.sequences if w.name == TRAINING_WORLD else None,
                           cache_dir=self.cache_dir, progress=self.bars, budgets=self.cfg.budgets,
                           loaded=ckpt, overwrite=True,
                           overrides={"train": {"detect": run_detect.model_dump(mode="json")}})
                if m.coverage is not None:
                    write_coverage_predictions(w.preds[m.name], w.preds[m.coverage], find_grid(w.data))
            self._checkpoints.pop(m.name, None)  # detect was its last user: no checkpoint is held for long

    def cfar(self) -> None:
        """The CFAR baselines on each world's test frames (they need no training)."""
        from denserradar.cfar.pipeline import run_cfar
        from denserradar.geometry.budget import resolve_budgets
        from denserradar.io.axes import find_grid
        from denserradar.pipeline.config import cfar_method_name

        for w in self.worlds:
            test_frames = self.test_frames(w)
            # Candidates down to the score that yields the largest budget, so every budget can be evaluated
            # (resolved on the world's native grid, that of its radar files, as evaluate and detect resolve it).
            largest = resolve_budgets(self.cfg.budgets, find_grid(w.data)).largest
            for method, domain in self.exp.cfar_rows():
                name = cfar_method_name(method, domain)
                with self._step(f"{method.upper()}-CFAR ({domain}) on {w.name}"):
                    run_cfar(w.data, w.preds[name], method=method, domain=domain, config=self.cfg.cfar,
                             points=largest, workers=self.exp.workers, frame_keys=test_frames,
                             progress=self.bars, overwrite=True)

    def evaluate(self) -> None:
        """Score every table's rows on every world (``results/<world>/<table>``), with ``table_seeds.md``."""
        from denserradar.metrics.evaluate import evaluate_methods
        from denserradar.metrics.observed import unobserved_shares

        res = self.result
        for w in self.worlds:
            test_frames = self.test_frames(w)
            label = self.world_label(w)
            eval_cfg = self.cfg.eval
            if not eval_cfg.region.active:
                region = model_region(self.cfg, w.data)
                if region is not None:
                    eval_cfg = eval_cfg.model_copy(update={"region": region})
            for table in self.tables:
                methods = self._row_methods(w, table.rows)
                sub = self.out / "results" / w.name / table.folder
                gt_dir = w.gt[table.gt]
                with self._step(f"evaluate ({table.title.split(' —')[0]}, {w.name})"):
                    result = evaluate_methods(gt_dir, methods, sub, budgets=self.cfg.budgets, config=eval_cfg,
                                              frames=test_frames,
                                              figure_frames=self.exp.figure_frames if table.folder == "comparison"
                                              else 0, overwrite=True, progress=self.bars, radar_data=w.data,
                                              world=label)
                res.results[(w.name, table.folder)] = result
                if table.folder == "comparison" and w is self.worlds[0]:
                    res.comparison = result
                if table.folder == "ablation" and w is self.worlds[0]:
                    res.ablation = result
                thresholds = {name: {b: p["threshold"] for b, p in result.budget_points[name].items()}
                              for name in methods}
                shares = unobserved_shares(gt_dir, methods, thresholds, result.frames, region=eval_cfg.region)
                _write_seed_tables(result, sub, list(table.rows), self.methods_of, title=table.title,
                                   world_label=label, reference=table.rows[0], shares=shares,
                                   deterministic=self.cfar_labels, seed_of=self.seed_of)

    def odometry(self) -> None:
        """Downstream radar odometry on every compared method's clouds, per world (pipeline/odometry.py),
        the coverage-extraction rows included: that read-out holds the odometry's track where the paper's
        extraction crowds the points into a narrow azimuth band (``benchmarks/odometry.md``)."""
        from denserradar.pipeline.odometry import TITLE, odometry_block

        rows = list(self.tables[0].rows)
        for w in self.worlds:
            with self._step(f"radar odometry ({w.name})"):
                block = odometry_block(self.cfg, self.out / "results" / w.name, w.data, self._row_methods(w, rows),
                                       self.test_frames(w), gt=w.gt.get("dense"),
                                       quiet=not self.bars)  # its bars only
                self.result.tables[f"{TITLE} — {self.world_label(w)}"] = block.table

    def summary(self) -> ProtocolResult:
        """``OUT/summary.md``: every world's tables as the results folders hold them, and the step timings."""
        self.result.worlds = {w.name: self.world_label(w) for w in self.worlds}
        _write_summary(self.result, self.tables)
        return self.result

    # ------------------------------------------------------------------ what the steps share
    def test_frames(self, world: World) -> list[str]:
        """The frames every method is scored on in ``world``: those the first learned method was detected on
        (the held-out frames of the training world, every frame of a test world)."""
        return sorted(_frames_of(world.preds[self.learned[0].name]))

    def world_label(self, world: World) -> str:
        """How the tables name ``world``; the training world's label names the split of the first run."""
        from denserradar.pipeline.config import TRAINING_WORLD

        if world.name != TRAINING_WORLD:
            return world.label
        if self._split_text is None:
            self.checkpoint(self.learned[0])
        return f"{world.label}; {self._split_text}"

    def checkpoint(self, method: LearnedMethod) -> dict:
        """The finished checkpoint of ``method``, read from disk once per run (train's reuse check, detect on
        every world and the split description share it), without its optimizer and scheduler states (only
        training needs them, and it reads its own files)."""
        if method.name not in self._checkpoints:
            from denserradar.train.checkpoint import load_checkpoint
            from denserradar.train.split import describe_split

            ckpt = load_checkpoint(self._checkpoint_path(method))
            self._checkpoints[method.name] = {k: v for k, v in ckpt.items()
                                              if k not in ("optimizers", "schedulers")}
            if method.name == self.learned[0].name and self._split_text is None:
                self._split_text = describe_split(self._checkpoints[method.name]["split"])
        return self._checkpoints[method.name]

    def _checkpoint_path(self, method: LearnedMethod) -> Path:
        return self.out / "runs" / method.name / "checkpoint.pt"

    def _step(self, name: str):
        return _step(self.console, name, self.timings)

    def _scoring_gt(self) -> list[str]:
        """The GT variants the tables are scored against (the others supervise training only)."""
        return list(dict.fromkeys(t.gt for t in self.tables))

    def _row_methods(self, world: World, rows) -> dict[str, Path]:
        """``{evaluate name: PRED_DIR}`` of every method (every seed) of ``rows``, in row order."""
        return {_display(label, m, self.methods_of[label], self.seed_of): world.preds[m] for label in rows
                for m in self.methods_of[label]}

    def _train(self, m: LearnedMethod) -> Path:
        """Train one run at one seed into ``out/runs/<method>`` (resumed from ``checkpoint_last.pt``)."""
        from denserradar.pipeline.config import load_project_config

        run_dir = self.out / "runs" / m.name
        final = self._checkpoint_path(m)
        overrides = run_config(self.cfg, m.run)
        overrides["train"]["seed"] = int(m.seed)
        run_cfg = load_project_config(overrides=overrides)
        gt_dir = self.gt_dirs[m.run.gt]
        if final.is_file():
            # Reuse a finished run only if it was trained with this very config (as `train --resume` checks).
            from denserradar.train.loop import training_config, training_hash

            want = training_hash(training_config(run_cfg.model, run_cfg.train))
            have = self.checkpoint(m)["config_hash"]
            if have != want:
                raise ConfigError(f"{final}: run {m.run_name!r} was trained with another config (hash {have}, now "
                                  f"{want}); use another --out or delete that run folder")
            stale = self._trained_on_other_inputs(self.checkpoint(m), gt_dir)
            if stale is None:
                self.console.print(f"{m.run_name}: checkpoint exists with the same config, reused ({final})")
                return final
            # the protocol owns its run folders: a model of other inputs is retrained, never scored as this one
            self.console.print(f"{m.name}: trained on {stale}; retrained")
            self._checkpoints.pop(m.name, None)
            from denserradar.train.loop import train

            return Path(train(run_cfg, data=self.data, gt_dir=gt_dir, out_dir=run_dir, overwrite=True,
                              cache_dir=self.cache_dir, progress=self.bars, summary=not self.quiet))
        resume = (run_dir / "checkpoint_last.pt").is_file()
        nproc = self.exp.nproc_per_node
        if nproc > 1:
            # Multi-GPU / multi-process: the same train command under torchrun (DDP).
            run_dir.mkdir(parents=True, exist_ok=True)
            cfg_path = run_dir / "run_config.yaml"
            save_config(run_cfg, run_dir, "run_config.yaml")
            cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={nproc}", "-m", "denserradar",
                   *(["--quiet"] if self.quiet else []), "train", "--config", str(cfg_path), "--data", str(self.data),
                   "--gt", str(gt_dir), "--out", str(run_dir), "--cache", str(self.cache_dir),
                   "--progress" if self.bars else "--no-progress"]
            if resume:
                cmd.append("--resume")
            self.console.print("running: " + " ".join(cmd))
            subprocess.run(cmd, check=True,
                           env={**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")})
            return final
        from denserradar.train.loop import train

        return Path(train(run_cfg, data=self.data, gt_dir=gt_dir, out_dir=run_dir, resume=resume,
                          cache_dir=self.cache_dir, progress=self.bars, summary=not self.quiet))


    def _trained_on_other_inputs(self, ckpt: dict, gt_dir: Path) -> str | None:
        """What a finished run's checkpoint learned from that differs from this run's inputs (the GT folder's
        config, the training data's fingerprint), or None; a checkpoint that does not record it is taken as
        it is (written before they were recorded)."""
        from denserradar.io.batch import read_meta
        from denserradar.io.fingerprint import fingerprint_mismatch, read_fingerprint

        had_gt, gt_now = ckpt.get("gt_config_hash"), (read_meta(gt_dir) or {}).get("config_hash")
        if had_gt is not None and gt_now is not None and had_gt != gt_now:
            return f"another GT ({gt_dir}: config hash {had_gt}, now {gt_now})"
        had_fp = read_fingerprint(ckpt)
        if had_fp:
            from denserradar.io.fingerprint import fingerprint_of

            if self._data_fingerprint is None:  # one read of the training data for every run of the protocol
                self._data_fingerprint = fingerprint_of(self.data)
            missing = sorted(set(had_fp) - set(self._data_fingerprint))
            why = (f"sequences {missing} it trained on are not in the data" if missing
                   else fingerprint_mismatch(had_fp, self._data_fingerprint))
            if why is not None:
                return f"another dataset ({self.data}: {why})"
        return None


def run_protocol(cfg, *, out: Path | None = None, quiet: bool | None = None,
                 progress: bool | None = None) -> ProtocolResult:
    """Run (or resume) the whole protocol described by an experiment config: ``Protocol(...).run()``
    (see :class:`Protocol` for ``quiet`` and ``progress``, and the module docstring for the layout)."""
    return Protocol(cfg, out=out, quiet=quiet, progress=progress).run()


def model_region(cfg, data: Path):
    """The region the learned runs were given (fair field of view): the physical elevation span of
    their ``train.data.elevation_rows`` crop (the intersection over runs), half a cell beyond the outer
    row centres; None when no run crops. Every method and the GT are scored inside it."""
    from denserradar.io.axes import find_grid
    from denserradar.metrics.config import EvalRegion

    grid = find_grid(data)
    lo, hi = -np.inf, np.inf
    for run in cfg.experiment.runs.values():
        rows = run_config(cfg, run)["train"]["data"].get("elevation_rows")
        if rows is None:
            continue
        el = grid.elevation_deg[int(rows[0]):int(rows[1])]
        half = abs(grid.elevation_step_deg) / 2.0
        lo, hi = max(lo, float(el.min()) - half), min(hi, float(el.max()) + half)
    if not np.isfinite(lo):
        return None
    return EvalRegion(elevation_deg=(lo, hi))


def _simulate(synth, data: Path, *, workers: int) -> None:
    from denserradar.synth.sequence import synthesize_dataset

    synthesize_dataset(data, sequences=synth.sequences, frames=synth.frames, preset=synth.preset, seed=synth.seed,
                       weather=synth.weather, workers=workers, config=synth)


def _display(label: str, method: str, methods: list[str], seed_of: dict[str, int]) -> str:
    """The evaluate name of one seed's method: the row label itself when there is one run, else
    ``label [seed k]`` with ``k`` the method's training seed (``seed_of``, :attr:`Protocol.seed_of`; not parsed
    from the name: runs sharing a label, ``denserradar`` at seed 0 beside ``denserradar_s1`` at seed 1, carry
    no ``__sK`` suffix)."""
    return label if len(methods) == 1 else f"{label} [seed {seed_of[method]}]"


def _write_seed_tables(result, folder: Path, rows: list[str], seeds_of: dict[str, list[str]], *, title: str,
                       world_label: str, reference: str, shares: dict | None = None,
                       deterministic: Collection[str] = (), seed_of: dict[str, int]) -> None:
    """``table_seeds.md``: mean ± std over seeds per row, and how the reference row compares with the
    others (ratios, ✓ where its lead exceeds the spread; ``deterministic`` rows, CFAR, have a known spread
    of 0)."""
    from denserradar.io.atomic import write_text
    from denserradar.report.tables import markdown_lead_table, markdown_seed_table, seed_statistics

    table = result.table()
    per_seed = {label: [table[_display(label, m, seeds_of[label], seed_of)] for m in seeds_of[label]]
                for label in rows}
    stats = seed_statistics(per_seed, result.budgets, deterministic=deterministic)
    flagged = {(label, b) for label in rows for m in seeds_of[label] for (mm, b) in result.flagged()
               if mm == _display(label, m, seeds_of[label], seed_of)}
    n_seeds = max(len(v) for v in seeds_of.values() if v)
    caption = (f"{title} — scored on: {world_label}. Every method and the GT scored inside the same region: "
               f"{result.config.region.describe()}.")
    md = markdown_seed_table(stats, budgets=result.budgets, caption=caption,
                             notes=[f"RPCD/RPCA, mean±std over training seeds ({n_seeds} per learned row; CFAR is "
                                    f"deterministic); {len(result.frames)} frames; budgets scaled to the grid."]
                             + (["† achieved points/frame outside the budget tolerance."] if flagged else []),
                             flagged=flagged)
    md += "\n\n" + markdown_lead_table(stats, reference, budgets=result.budgets,
                                        caption=f"{reference}: ratio of means (RPCD/RPCA); ✓ = lead larger than "
                                                "the spread (mean difference > std + std), ✗ = not")
    if shares is not None:
        from denserradar.report.tables import budget_header

        md += ("\n\nShare of each row's points in space the GT never observed (beyond what the LiDAR saw "
               "along the ray: below the ground, behind walls, outside its view), mean±std over seeds:\n\n")
        md += "| " + " | ".join(["method"] + [budget_header(b) for b in result.budgets]) + " |\n"
        md += "|" + "---|" * (len(result.budgets) + 1) + "\n"
        for label in rows:
            cells = []
            for b in result.budgets:
                vals = [shares[_display(label, m, seeds_of[label], seed_of)][b] for m in seeds_of[label]]
                vals = [v for v in vals if not np.isnan(v)]
                if not vals:
                    cells.append("—")
                    continue
                mean = sum(vals) / len(vals)
                std = (sum((v - mean) ** 2 for v in vals) / (len(vals) - 1)) ** 0.5 if len(vals) > 1 else 0.0
                cells.append(f"{100 * mean:.0f}±{100 * std:.0f} %")
            md += "| " + " | ".join([label] + cells) + " |\n"
    write_text(folder / "table_seeds.md", md + "\n")


def _frames_of(pred_dir: Path) -> list[str]:
    from denserradar.io.predictions import list_frames

    return [str(k) for k in list_frames(pred_dir)]


def _write_summary(res: ProtocolResult, tables: list[ScoredTable]) -> None:
    from denserradar.io.atomic import write_text
    from denserradar.pipeline.odometry import TITLE

    lines = ["# denserradar protocol results", "", f"config hash: `{res.config_hash}`", ""]
    headings = {t.folder: t.heading for t in tables}
    order = [f for f in ("comparison", "comparison_native", "comparison_ungated", "ablation") if f in headings]
    for world, wlabel in res.worlds.items():
        for folder in order:
            md = res.out / "results" / world / folder / "table_seeds.md"
            if (world, folder) not in res.results and not md.is_file():
                continue
            key = f"{headings[folder]} — {wlabel}"
            res.tables[key] = md.read_text() if md.is_file() else ""
            lines += [f"## {key}", "", res.tables[key], ""]
    for world, wlabel in res.worlds.items():  # the odometry block (pipeline/odometry.py)
        key, written = f"{TITLE} — {wlabel}", res.out / "results" / world / "odometry" / "table.md"
        if key not in res.tables and written.is_file():  # a summary() after an earlier run's odometry step
            res.tables[key] = written.read_text().removesuffix("\n")
        if odometry := res.tables.get(key):
            lines += [f"## {key}", "", odometry, "",
                      f"![trajectories](results/{world}/odometry/trajectories.png)", ""]
    lines += ["## Step timings", "", "| step | seconds |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in res.timings.items()]
    lines += [f"| **total** | {sum(res.timings.values()):.1f} |", ""]
    write_text(res.out / "summary.md", "\n".join(lines))
