"""``denserradar synth``: simulate a dataset in K-Radar's on-disk layout."""

from __future__ import annotations

from pathlib import Path

import typer


def synth(
    out: Path = typer.Argument(..., help="Output dataset root (created; sequences go to OUT/1, OUT/2, ...)."),
    sequences: int = typer.Option(2, "--sequences", "-s", min=1, help="Number of sequences."),
    frames: int = typer.Option(40, "--frames", "-f", min=1, help="Labelled frames per sequence (10 Hz)."),
    preset: str = typer.Option("mini", "--preset", "-p", help="Radar grid + LiDAR preset: mini or kradar."),
    seed: int = typer.Option(0, "--seed", help="Random seed (same seed, same files)."),
    weather: str | None = typer.Option(None, "--weather", "-w",
                                          help="normal, overcast, fog, rain, sleet, lightsnow, heavysnow or mixed "
                                               "(default: the config's, normal)."),
    workers: int = typer.Option(1, "--workers", "-j", min=1, help="Worker processes."),
    config: Path | None = typer.Option(None, "--config", "-c", help="YAML with a `synth:` section of overrides."),
    strict: bool = typer.Option(False, "--strict", help="Stop at the first failing frame."),
):
    """Simulate street sequences (LiDAR, 4D radar tensors, labels, exact surface truth) in K-Radar's layout.

    Resumable: complete frames are skipped, so rerunning an interrupted command finishes the job;
    a different config for the same OUT is refused. Same seed → identical files.

    Example (3 small sequences of 60 frames on 2 processes, then inspect them):

        denserradar synth data/sim --sequences 3 --frames 60 --preset mini --seed 7 --workers 2
        denserradar info data/sim
    """
    import time

    from rich.console import Console
    from rich.table import Table

    from denserradar.config import load_project_config
    from denserradar.errors import ConfigError
    from denserradar.synth.config import WEATHER_CONDITIONS
    from denserradar.synth.sequence import synthesize_dataset

    if preset not in ("mini", "kradar"):
        raise ConfigError(f"--preset must be mini or kradar, got {preset!r}")
    cfg = load_project_config(config).synth
    weather = weather or cfg.weather
    if weather != "mixed" and weather not in cfg.weather_conditions:
        raise ConfigError(f"--weather must be one of {list(WEATHER_CONDITIONS) + ['mixed']}, got {weather!r}")
    console = Console(stderr=True)
    t0 = time.perf_counter()
    results = synthesize_dataset(out, sequences=sequences, frames=frames, preset=preset, seed=seed,
                                 weather=weather, workers=workers, strict=strict, config=cfg, progress=True)
    for r in results:
        if r.status == "failed":
            console.print(f"[red]failed[/red] {r.key}: {r.error}")
    wall = time.perf_counter() - t0
    table = Table(title=f"denserradar synth → {out}")
    for col in ("sequence", "written", "skipped", "failed", "s/frame"):
        table.add_column(col, justify="right")
    by_seq: dict[str, list] = {}
    for r in results:
        by_seq.setdefault(r.sequence, []).append(r)
    for name, rs in sorted(by_seq.items(), key=lambda kv: int(kv[0])):
        written = [r for r in rs if r.status == "done"]
        mean = sum(r.seconds for r in written) / len(written) if written else 0.0
        table.add_row(name, str(len(written)), str(sum(r.status == "skipped" for r in rs)),
                      str(sum(r.status == "failed" for r in rs)), f"{mean:.2f}")
    console.print(table)
    console.print(f"{len(results)} frames in {wall:.1f} s; read it with: denserradar info {out}")
    if any(r.status == "failed" for r in results):
        raise typer.Exit(1)
