"""The paper's protocol as one resumable pipeline: data → dense / single-frame GT → train every run →
detect → CFAR baselines → evaluation at fixed point budgets → Table II / Table III + figures.

``denserradar demo`` and ``denserradar experiment`` both run :func:`run_protocol`; the demo only differs
by its built-in configuration (a small simulated world, two learned methods, short training).

Layout of ``OUT`` (every step skips what is already complete, so a rerun resumes)::

    OUT/config.yaml            resolved config (+ hash)
    OUT/data/                  simulated dataset (when experiment.data is not given)
    OUT/gt/dense|single|single_native/
    OUT/runs/<run>/            checkpoints, logs
    OUT/pred/<method>/         point clouds of every method (contract format)
    OUT/results/comparison/    Table II (methods × budgets), curves, BEV figures
    OUT/results/ablation/      Table III
    OUT/summary.md             both tables and the step timings
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console

from denserradar.config import config_hash, deep_merge, save_config
from denserradar.errors import ConfigError

console = Console(stderr=True)


@dataclass
class ProtocolResult:
    out: Path
    config_hash: str = ""
    comparison: object | None = None  # EvalResult of Table II
    ablation: object | None = None  # EvalResult of Table III
    timings: dict[str, float] = field(default_factory=dict)
    tables: dict[str, str] = field(default_factory=dict)


@contextlib.contextmanager
def _step(name: str, timings: dict[str, float]):
    """Announce a step, time it into ``timings`` and confirm it when it succeeds."""
    console.rule(f"[bold]{name}")
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = time.perf_counter() - t0
    console.print(f"[green]✓[/] {name} ({timings[name]:.1f} s)")


def gt_variants(cfg) -> dict[str, object]:
    """The GT configs the runs need: ``dense`` (window t, factor 2), ``single`` (t = 0, factor 2: ablation D),
    ``single_native`` (t = 0, factor 1: RPD-Net's supervision on the radar's native grid)."""
    need = {"dense"} | {r.gt for r in cfg.experiment.runs.values()}
    variants = {"dense": cfg.gt}
    if "single" in need:
        variants["single"] = cfg.gt.model_copy(update={"window": 0})
    if "single_native" in need:
        variants["single_native"] = cfg.gt.model_copy(update={"window": 0, "factor": 1})
    return variants


def run_config(cfg, run) -> dict:
    """The project config of one run: the base sections with the run's partial overrides."""
    base = cfg.model_dump(mode="json")
    merged = {"model": deep_merge(base["model"], run.model), "train": deep_merge(base["train"], run.train)}
    if cfg.experiment.sequences is not None:
        merged["train"]["data"]["sequences"] = list(cfg.experiment.sequences)
    return merged


def _train_run(cfg, name: str, run, data: Path, gt_dir: Path, run_dir: Path) -> Path:
    from denserradar.config import load_project_config

    final = run_dir / "checkpoint.pt"
    run_cfg = load_project_config(overrides=run_config(cfg, run))
    if final.is_file():
        # Reuse a finished run only if it was trained with this very config (as `train --resume` checks).
        from denserradar.train.checkpoint import load_checkpoint
        from denserradar.train.loop import training_config

        want = config_hash(training_config(run_cfg.model, run_cfg.train))
        have = load_checkpoint(final)["config_hash"]
        if have != want:
            raise ConfigError(f"{final}: run {name!r} was trained with another config (hash {have}, now {want}); "
                              "use another --out or delete that run folder")
        console.print(f"{name}: checkpoint exists with the same config, reused ({final})")
        return final
    resume = (run_dir / "checkpoint_last.pt").is_file()
    nproc = cfg.experiment.nproc_per_node
    if nproc > 1:
        # Multi-GPU / multi-process: the same train command under torchrun (DDP).
        run_dir.mkdir(parents=True, exist_ok=True)
        cfg_path = run_dir / "run_config.yaml"
        save_config(run_cfg, run_dir, "run_config.yaml")
        cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={nproc}", "-m", "denserradar",
               "train", "--config", str(cfg_path), "--data", str(data), "--gt", str(gt_dir), "--out", str(run_dir)]
        if resume:
            cmd.append("--resume")
        console.print("running: " + " ".join(cmd))
        subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")})
        return final
    from denserradar.train.loop import train

    return Path(train(run_cfg, data=data, gt_dir=gt_dir, out_dir=run_dir, resume=resume))


def run_protocol(cfg, *, out: Path | None = None, quiet: bool = False) -> ProtocolResult:
    """Run (or resume) the whole protocol described by an experiment config; see the module docstring."""
    exp = cfg.experiment
    out = Path(out if out is not None else exp.out)
    out.mkdir(parents=True, exist_ok=True)
    res = ProtocolResult(out=out, config_hash=save_config(cfg, out))
    t = res.timings

    # 1. data -------------------------------------------------------------------------------------
    if exp.data is None:
        data = out / "data"
        with _step("simulate the world", t):
            from denserradar.synth.sequence import synthesize_dataset

            s = cfg.synth
            synthesize_dataset(data, sequences=s.sequences, frames=s.frames, preset=s.preset, seed=s.seed,
                               weather=s.weather, workers=exp.workers, config=s)
    else:
        data = Path(exp.data)

    # 2. ground truth -----------------------------------------------------------------------------
    from denserradar.gt.runner import run_gt

    gt_dirs: dict[str, Path] = {}
    for variant, gcfg in gt_variants(cfg).items():
        gt_dirs[variant] = out / "gt" / variant
        with _step(f"ground truth: {variant} (window {gcfg.window}, factor {gcfg.factor})", t):
            run_gt(gcfg, data, gt_dirs[variant], workers=exp.workers, save_stitched=False, sequences=exp.sequences)

    # 3-4. learned methods ------------------------------------------------------------------------
    from denserradar.train.detect import detect

    preds: dict[str, Path] = {}
    for name, run in exp.runs.items():
        run_dir = out / "runs" / name
        with _step(f"train {name}", t):
            ckpt = _train_run(cfg, name, run, data, gt_dirs[run.gt], run_dir)
        with _step(f"detect {name}", t):
            preds[name] = out / "pred" / name
            detect(ckpt, data, preds[name], frames="auto", sequences=exp.sequences, progress=not quiet,
                   budgets=cfg.eval.budgets)

    # 5. CFAR baselines (on the test frames only: they need no training) ---------------------------
    from denserradar.cfar.pipeline import run_cfar
    from denserradar.geometry.grid import RadarGrid
    from denserradar.metrics.budget import scale_budgets
    from denserradar.io.predictions import list_frames as list_prediction_frames
    from denserradar.pipeline.config import cfar_label, cfar_method_name

    first = next(iter(exp.runs))
    test_frames = [str(k) for k in list_prediction_frames(preds[first])]
    # Candidates down to the score that yields the largest budget, so every budget can be evaluated.
    largest_budget = max(scale_budgets(cfg.eval.budgets, RadarGrid.find(data)))
    cfar_names: list[str] = []
    labels = {name: run.label for name, run in exp.runs.items()}
    for domain in exp.cfar_domains:
        for method in exp.cfar_methods:
            name = cfar_method_name(method, domain)
            cfar_names.append(name)
            labels[name] = cfar_label(method, domain)
            with _step(f"{method.upper()}-CFAR ({domain})", t):
                preds[name] = out / "pred" / name
                run_cfar(data, preds[name], method=method, domain=domain, config=cfg.cfar,
                         points=largest_budget, workers=exp.workers, sequences=exp.sequences,
                         frame_keys=test_frames, progress=not quiet)

    # 6. evaluation -------------------------------------------------------------------------------
    from denserradar.metrics.evaluate import evaluate_methods

    comparison = [n for n, r in exp.runs.items() if r.table in ("comparison", "both")]
    comparison += cfar_names
    ablation = [n for n, r in exp.runs.items() if r.table in ("ablation", "both")]
    with _step("evaluate (Table II)", t):
        res.comparison = evaluate_methods(gt_dirs["dense"], {labels[n]: preds[n] for n in comparison},
                                          out / "results" / "comparison", config=cfg.eval, frames=test_frames,
                                          figure_frames=exp.figure_frames, overwrite=True, progress=not quiet)
    if len(ablation) > 1:
        with _step("evaluate (Table III)", t):
            res.ablation = evaluate_methods(gt_dirs["dense"], {labels[n]: preds[n] for n in ablation},
                                            out / "results" / "ablation", config=cfg.eval, frames=test_frames,
                                            figure_frames=0, overwrite=True, progress=not quiet)
    _write_summary(res)
    return res


def _write_summary(res: ProtocolResult) -> None:
    from denserradar.io.atomic import write_text

    lines = ["# denserradar protocol results", "", f"config hash: `{res.config_hash}`", ""]
    for title, folder, result in (("Table II — comparison (RPCD/RPCA)", "comparison", res.comparison),
                                  ("Table III — ablation", "ablation", res.ablation)):
        if result is None:
            continue
        md = res.out / "results" / folder / "table.md"
        res.tables[title] = md.read_text() if md.is_file() else ""
        lines += [f"## {title}", "", res.tables[title], ""]
    lines += ["## Step timings", "", "| step | seconds |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in res.timings.items()]
    lines += [f"| **total** | {sum(res.timings.values()):.1f} |", ""]
    write_text(res.out / "summary.md", "\n".join(lines))
