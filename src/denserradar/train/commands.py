"""``denserradar train`` and ``denserradar detect`` (torch is imported inside the commands)."""

from __future__ import annotations

from pathlib import Path

import typer


def train(
    config: Path | None = typer.Option(None, "--config", "-c", help="YAML of partial config overrides."),
    data: Path = typer.Option(..., "--data", help="Dataset root (K-Radar layout, real or simulated)."),
    gt: Path = typer.Option(..., "--gt", help="GT folder from `denserradar gt` (factor 2; factor 1 for rpdnet)."),
    out: Path = typer.Option(..., "--out", help="Run folder (checkpoints, logs, config, split)."),
    model: str | None = typer.Option(None, "--model", help="denserradar | rpdnet (overrides model.name)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out exactly."),
    cache: Path | None = typer.Option(None, "--cache", help="Radar cache root (default OUT/cache)."),
    steps: int | None = typer.Option(None, "--steps", help="Override train.steps."),
    device: str = typer.Option("auto", "--device", help="auto | cpu | cuda."),
    strict: bool = typer.Option(False, "--strict", help="Fail on the first bad frame instead of skipping it."),
    no_gan: bool = typer.Option(False, "--no-gan", help="rpdnet: focal loss only, no adversarial critic."),
):
    """Train a point-cloud detector on radar tensors + dense GT.

    Example (CPU, the mini simulated grid):

      denserradar train --config configs/mini.yaml --data data/sim --gt data/gt --out runs/mini

    RPD-Net (native-grid, single-frame GT: `denserradar gt DATA GT1 --window 0 --factor 1`):

      denserradar train --model rpdnet [--no-gan] --data data/sim --gt GT1 --out runs/rpdnet

    Distributed (2 processes; gloo on CPU, NCCL on GPUs):

      torchrun --standalone --nproc_per_node=2 -m denserradar train --data data/sim --gt data/gt --out runs/ddp
    """
    from denserradar.config import load_project_config
    from denserradar.train.loop import train as run_train

    overrides: dict = {}
    if steps is not None:
        overrides["train"] = {"steps": steps}
    if no_gan:
        overrides["model"] = {"rpdnet": {"use_gan": False}}
    cfg = load_project_config(config, overrides or None)
    ckpt = run_train(cfg, data=data, gt_dir=gt, out_dir=out, resume=resume, model=model, cache_dir=cache,
                     device=device, strict=strict)
    typer.echo(f"checkpoint: {ckpt}")


def detect(
    data: Path = typer.Argument(..., help="Dataset root (K-Radar layout)."),
    out: Path = typer.Argument(..., help="Output PRED_DIR."),
    checkpoint: Path = typer.Option(..., "--checkpoint", help="checkpoint.pt of `denserradar train`."),
    threshold: float | None = typer.Option(None, "--threshold", help="Keep voxels with probability > T."),
    points: int | None = typer.Option(None, "--points", help="Keep the top N voxels per frame."),
    max_points: int | None = typer.Option(None, "--max-points",
                                             help="Candidate cap per frame (default 2x the largest scaled budget)."),
    min_score: float | None = typer.Option(None, "--min-score", help="Candidate probability floor (0.01)."),
    frames: str = typer.Option("auto", "--frames", help="auto (all but training frames) | all | val."),
    cache: Path | None = typer.Option(None, "--cache", help="Radar cache root (default beside the checkpoint)."),
    batch_size: int | None = typer.Option(None, "--batch-size", help="Frames per forward pass."),
    device: str = typer.Option("auto", "--device", help="auto | cpu | cuda."),
    strict: bool = typer.Option(False, "--strict", help="Fail on the first bad frame."),
):
    """Write per-frame point clouds (x, y, z, power, doppler, score) of a trained model.

    Example:

      denserradar detect --checkpoint runs/mini/checkpoint.pt data/sim preds/denserradar

    Then: denserradar evaluate --gt data/gt --pred denserradar=preds/denserradar results/
    """
    from rich.console import Console
    from rich.table import Table

    from denserradar.train.detect import detect as run_detect

    if threshold is not None and points is not None:
        raise typer.BadParameter("give --threshold or --points, not both")
    s = run_detect(checkpoint, data, out, threshold=threshold, points=points, min_score=min_score,
                   max_points=max_points, frames=frames, cache_dir=cache, batch_size=batch_size, device=device,
                   strict=strict)
    table = Table(title=f"detect -> {out}")
    table.add_column("item")
    table.add_column("value", justify="right")
    for k in ("frames", "written", "skipped", "mean_points", "max_points"):
        table.add_row(k, f"{s[k]:.1f}" if isinstance(s[k], float) else str(s[k]))
    table.add_row("failed", str(len(s["failed"])))
    Console().print(table)
    for key, problem in s["failed"][:10]:
        Console().print(f"[yellow]skipped {key}: {problem}[/yellow]")
