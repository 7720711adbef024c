"""``denserradar synth``: simulate a dataset in K-Radar's on-disk layout."""

from __future__ import annotations

from pathlib import Path

import typer

from denserradar.cli_options import config_default, progress_option, renamed_sequences_option


def synth(
    out: Path = typer.Argument(..., help="Output dataset root (created; sequences go to OUT/1, OUT/2, ...)."),
    n_sequences: int | None = typer.Option(None, "--n-sequences", min=1, help="Number of sequences, named 1, 2, "
                                           "... " + config_default("synth.sequences")),
    frames: int | None = typer.Option(None, "--frames", "-f", min=1, help="Labelled frames per sequence at 10 Hz "
                                      + config_default("synth.frames")),
    preset: str | None = typer.Option(None, "--preset", "-p", help="Radar grid + LiDAR preset: mini or kradar "
                                      + config_default("synth.preset")),
    seed: int | None = typer.Option(None, "--seed", help="Random seed; same seed, same files "
                                    + config_default("synth.seed")),
    weather: str | None = typer.Option(None, "--weather", "-w", help="normal, overcast, fog, rain, sleet, lightsnow, "
                                       "heavysnow, mixed (drawn per sequence), cycle (sequence i: the i-th "
                                       "condition, modulo 7) or a comma-separated list, one per sequence in turn "
                                       "(normal,rain,heavysnow) " + config_default("synth.weather")),
    workers: int = typer.Option(1, "--workers", "-j", min=1, help="Worker processes."),
    config: Path | None = typer.Option(None, "--config", "-c", help="YAML with a `synth:` section of overrides "
                                       "(default: none, the built-in config)."),
    strict: bool = typer.Option(False, "--strict", help="Stop at the first failing frame."),
    realism: bool = typer.Option(False, "--realism", help="Write no dataset: print the realism report of this "
                                                           "world (min(frames, 3) frames, clear + each adverse "
                                                           "condition; radar and LiDAR statistics) and save it to "
                                                           "OUT/realism.json."),
    progress: bool | None = progress_option(),
    renamed_sequences: str | None = renamed_sequences_option(),
    overwrite: bool = typer.Option(False, "--overwrite", help="When OUT holds a simulated dataset of another config (or more sequences than --n-sequences), delete what synth wrote there (meta.json, the axis .mat files and the numbered sequence folders) and start again. Never a folder another command wrote."),
):
    """Simulate street sequences (LiDAR, 4D radar tensors, labels, exact surface truth) in K-Radar's layout.

    Resumable: complete frames are skipped, so rerunning an interrupted command finishes the job; a different config for the same OUT is refused. Same seed → identical files.

    Example (step 1 of the walk-through: the first example of synth, info, gt, cfar, train, detect, evaluate and odometry, pasted in order; two small sequences on 2 processes, then inspect them):

        denserradar synth data/sim --n-sequences 2 --frames 40 --seed 7 -j 2

        denserradar info data/sim
        denserradar synth /tmp/realism --realism --seed 101   # realism report

    Next: `denserradar gt --help`.
    """
    import time

    from rich.table import Table

    from denserradar.cli_options import refuse_renamed_sequences, wants_progress
    from denserradar.cli_support import console as make_console
    from denserradar.cli_support import output_dir
    from denserradar.config import flag_overrides, load_section
    from denserradar.errors import ConfigError
    from denserradar.synth.config import SynthConfig
    from denserradar.synth.sequence import synthesize_dataset

    refuse_renamed_sequences(renamed_sequences)
    output_dir(out)
    cfg = load_section(SynthConfig, "synth", config, flag_overrides({
        "synth.sequences": n_sequences, "synth.frames": frames, "synth.preset": preset, "synth.seed": seed,
        "synth.weather": weather}))
    try:
        cfg.check_weather()
    except ValueError as exc:
        raise ConfigError(f"--weather / synth.weather: {exc}") from None
    if realism:
        from denserradar.io.atomic import write_json
        from denserradar.synth.realism import format_report, realism_report

        rep = realism_report(cfg.preset, frames=min(cfg.frames, 3), seed=cfg.seed, cfg=cfg)
        print(format_report(rep))
        Path(out).mkdir(parents=True, exist_ok=True)
        write_json(out / "realism.json", rep)
        return
    console = make_console(stderr=True)
    t0 = time.perf_counter()
    results = synthesize_dataset(out, sequences=cfg.sequences, frames=cfg.frames, preset=cfg.preset,
                                 seed=cfg.seed, weather=cfg.weather, workers=workers, strict=strict, config=cfg,
                                 progress=wants_progress(progress), overwrite=overwrite)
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
    from denserradar.cli_support import finish_batch

    finish_batch("synth", failed=sum(r.status == "failed" for r in results), total=len(results))
