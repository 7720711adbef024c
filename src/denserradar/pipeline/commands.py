"""CLI commands ``demo`` and ``experiment``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from denserradar.cli_options import config_default, progress_option


def demo(
    out: Path = typer.Option(Path("demo_out"), "--out", "-o", help="Results folder (steps cached and reused)."),
    quick: bool = typer.Option(False, "--quick", help="A smoke version under 2 minutes (tiny world, few steps; 85 s on 2 cores)."),
    config: Optional[Path] = typer.Option(None, "--config", "-c",
                                          help="YAML of partial overrides (default: none, the demo's config)."),
    generative: bool = typer.Option(False, "--generative", help="Also train and score the flow-matching "
                                    "detector (one seed; about 2 more minutes)."),
    progress: Optional[bool] = progress_option(),
):
    """Run the whole chain on a small simulated world and print a Table II-style comparison.

    Simulates 3 `mini` sequences (clear, rain, heavy snow), builds dense (t = 10) and single-frame GT, trains
    a small DenserRadar (3 seeds x 300 steps) and RPD-Net on the CPU, runs the devkit's cube CA-CFAR and polar
    CA-/OS-CFAR, and evaluates all at point budgets scaled to the grid on the held-out frames and on three
    unseen worlds (clear, rain, heavy snow).

    Examples:

        denserradar demo                 # 3 DenserRadar seeds, scored on 4 worlds

        denserradar demo --generative    # + the flow-matching detector

        denserradar demo --quick         # smoke test
    """
    from denserradar.cli_options import wants_progress
    from denserradar.cli_support import output_dir
    from denserradar.config import read_yaml
    from denserradar.pipeline.demo import run_demo

    output_dir(out, "--out")

    res = run_demo(out, quick=quick, overrides=read_yaml(config) if config else None,
                   progress=wants_progress(progress), generative=generative)
    _print_result(res)


def experiment(
    config: Path = typer.Option(..., "--config", "-c", help="Experiment YAML, e.g. configs/paper.yaml."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Results folder "
                                       + config_default("experiment.out", "as the config sets it")),
    data: Optional[Path] = typer.Option(None, "--data", help="K-Radar-layout dataset "
                                        + config_default("experiment.data", "simulate one into OUT/data")),
    nproc_per_node: Optional[int] = typer.Option(None, "--nproc-per-node", help="Train under torchrun with N "
                                                 "processes/GPUs " + config_default("experiment.nproc_per_node")),
    check: bool = typer.Option(False, "--check", help="Validate the config and print the plan; run nothing."),
    progress: Optional[bool] = progress_option(),
):
    """The paper's full protocol: GT (t = 10 and t = 0), DenserRadar (A) and ablations B/C/D, RPD-Net,
    CA-/OS-CFAR, evaluation at ~5k/10k/20k/50k points → Table II and Table III with figures.

    Every step is resumable: rerun the same command after an interruption.

    Examples:

        denserradar experiment -c configs/paper.yaml --data /data/kradar \\
            --out runs/paper

        denserradar experiment -c configs/paper.yaml --nproc-per-node 8   # 8 GPUs
    """
    from denserradar.cli_options import wants_progress
    from denserradar.cli_support import output_dir
    from denserradar.config import flag_overrides
    from denserradar.pipeline.config import load_experiment_config
    from denserradar.pipeline.runner import gt_variants, run_protocol, scored_tables

    cfg = load_experiment_config(config, flag_overrides({
        "experiment.data": None if data is None else str(data), "experiment.nproc_per_node": nproc_per_node}))
    output_dir(Path(out or cfg.experiment.out), "--out")
    if check:
        exp = cfg.experiment
        typer.echo(f"data: {exp.data or '(simulated: ' + cfg.synth.preset + ')'}")
        typer.echo(f"out: {out or exp.out}")
        typer.echo("ground truth: " + ", ".join(f"{k} (window {g.window}, factor {g.factor}, gate {g.gate})"
                                              for k, g in gt_variants(cfg).items()))
        from denserradar.pipeline.config import run_seeds

        for name, run in exp.runs.items():
            typer.echo(f"run {name}: {run.label}; gt={run.gt}; model overrides={run.model}; table={run.table}; "
                       f"seeds={run_seeds(exp, run)}" + ("; + coverage row" if run.coverage_row else ""))
        worlds = (["train (held-out frames)"] if exp.score_training_world else []) + [
            f"{k} ({w.label}: {w.data if w.data is not None else 'simulated ' + str(w.synth)})"
            for k, w in exp.test_worlds.items()]
        typer.echo("scored on: " + "; ".join(worlds))
        rows = ", ".join(f"{m.upper()}-CFAR ({d})" for m, d in exp.cfar_rows())
        typer.echo(f"CFAR: {rows or 'none'}; budgets: {cfg.budgets.points}")
        typer.echo("tables: " + "; ".join(f"{t.folder} (against GT {t.gt})" for t in scored_tables(cfg)))
        return
    _print_result(run_protocol(cfg, out=out, progress=wants_progress(progress)))


def _print_result(res) -> None:
    from denserradar.cli_support import console as make_console
    from denserradar.report.tables import console_markdown

    console = make_console()
    for title, table in res.tables.items():
        console.rule(title)
        console.print(console_markdown(table))  # the Markdown files stay wide; the console gets 80 columns
    total = sum(res.timings.values())
    console.print(f"\nresults: {res.out}/summary.md, {res.out}/results/ (total {total:.0f} s)")
