"""``denserradar odometry``: radar odometry on each method's point clouds, scored against reference poses."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from denserradar.cli_options import config_default, progress_option, sequences_option


def odometry(
    data: Path = typer.Argument(..., help="Dataset root (K-Radar or folder layout, real or `denserradar synth`)."),
    out: Path = typer.Argument(..., help="Results folder (TUM trajectories, frames.csv, summary.json, table.md, figure)."),
    pred: list[str] = typer.Option(..., "--pred", help="NAME=PRED_DIR point clouds with a doppler column, repeatable."),
    points: Optional[int] = typer.Option(None, "--points", min=1, help="Use the top-N points by score of each frame "
                                         + config_default("odometry.points", "every point")),
    reference: str = typer.Option("auto", "--reference",
                                  help="Reference poses: auto (simulator truth where present), truth, or "
                                       "file:PATH (LiDAR poses .npz/.npy, a folder of <seq>.npz, or {seq} in PATH)."),
    given: list[str] = typer.Option([], "--given", help="NAME=file:PATH LiDAR poses scored beside the radar rows "
                                                        "(e.g. LiDAR odometry as the upper reference; default: none)."),
    gt: Optional[Path] = typer.Option(None, "--gt", help="GT folder (`denserradar gt`, with radial velocity): also "
                                      "score each method's per-point Doppler against it (wrapped error to the "
                                      "nearest GT voxel within odometry.point_velocity_radius_m; default: not scored)."),
    ego_motion: Optional[str] = typer.Option(None, "--ego-motion", help="Ego velocity model: 3d, or planar (vz = 0 "
                                             "in the radar frame: a level-mounted radar on a ground vehicle) "
                                             + config_default("odometry.ego_motion")),
    sequences: Optional[list[str]] = sequences_option(),
    config: Optional[Path] = typer.Option(None, "--config", "-c",
                                          help="YAML overrides (section `odometry`; default: none, the built-in config)."),
    strict: bool = typer.Option(False, "--strict", help="Fail on the first bad frame instead of skipping it."),
    progress: Optional[bool] = progress_option(),
    overwrite: bool = typer.Option(False, "--overwrite", help="When OUT holds odometry results of other settings, delete what odometry wrote there (meta.json, summary.json, table.md, trajectories.png, reference/ and the previous methods' folders) and start again. Never a folder another command wrote, nor an input."),
):
    """Radar odometry from every method's clouds: Doppler ego-velocity + registration, scored by ATE, RPE, velocity error.

    Per frame: ego-velocity from the Doppler of the static points (robust fit, aliasing unwrapped on the grid's Doppler span), movers dropped, translation from Doppler and rotation registered onto a local map. Trajectories are written in TUM format (evo reads them); ATE is after SE(3) alignment, RPE is KITTI style (% and deg/100 m over fixed distances).

    Example (step 7, the last of the walk-through: odometry on the clouds of `detect` and `cfar`):

        denserradar odometry data/sim results/odometry --points 1940 \\
            --pred DenserRadar=preds/dr --pred CA-CFAR=preds/cacfar
    """
    from denserradar.cli_options import sequence_names, wants_progress
    from denserradar.cli_support import echo, existing, name_value_pairs, output_dir
    from denserradar.config import flag_overrides, load_section
    from denserradar.odometry.config import OdometryConfig
    from denserradar.odometry.runner import run_odometry

    existing(data, "dataset")
    if gt is not None:
        existing(gt, "GT folder")
    output_dir(out)
    preds = name_value_pairs(pred, "--pred", form="NAME=PRED_DIR")
    given_specs = name_value_pairs(given, "--given", form="NAME=file:PATH")
    cfg = load_section(OdometryConfig, "odometry", config,
                       flag_overrides({"odometry.points": points, "odometry.ego_motion": ego_motion}))
    seqs = sequence_names(sequences)
    res = run_odometry(data, out, preds, config=cfg, reference=reference, given=given_specs, sequences=seqs,
                       strict=strict, progress=wants_progress(progress),
                       overwrite=overwrite, gt=gt)
    echo(res.table)
    failed = {n: len(m.failed_frames) for n, m in res.methods.items() if m.failed_frames}
    if failed:
        echo("skipped frames: " + ", ".join(f"{n}: {k}" for n, k in failed.items()) + f" (see {out}/summary.json)")
    echo(f"results: {out}/table.md, {out}/summary.json, {out}/trajectories.png")
    from denserradar.cli_support import finish_batch

    scored = sum(len(s.radar_indices) for n in preds for s in res.methods[n].segments)
    finish_batch("odometry", failed=sum(failed.values()), total=scored + sum(failed.values()),
                 details=out / "summary.json", verb="skipped as bad")
