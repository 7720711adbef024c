"""The protocol's odometry block: radar odometry on every compared method's clouds at one budget, plus the
GT pipeline's LiDAR odometry as the upper reference, scored against the reference poses (the simulator's
truth on synthetic data; on real K-Radar the LiDAR odometry itself, which then scores 0 by construction).

Called by :meth:`denserradar.pipeline.runner.Protocol.odometry` after the evaluation; writes
``OUT/results/<world>/odometry/`` (``table.md``, ``summary.json``, TUM trajectories, ``trajectories.png``)
and ``OUT/results/<world>/odometry/lidar_poses/<seq>.npz``, for every world of the protocol.

Settings: the experiment's ``odometry`` section (:func:`odometry_config`).
Budget: the K-Radar-grid 20k points per frame (the paper's third budget), scaled to the grid like the
evaluation's budgets (:func:`odometry_points`: as given when ``budgets.scale_to_grid`` is off), each frame's
top-N points by score — chosen before any odometry result was seen; an ``odometry.points`` set in the
experiment config replaces it.
Frames: the test frames of the comparison (those the learned methods were not trained on), for every
method alike.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ODOMETRY_BUDGET_KRADAR = 20_000
TITLE = "Radar odometry (downstream)"


def odometry_points(cfg, grid) -> int:
    """Points per frame of the block on ``grid``: :data:`ODOMETRY_BUDGET_KRADAR` as the run's config turns a
    budget into points (``cfg.budgets.scale_to_grid``, :func:`~denserradar.geometry.budget.budget_points`)."""
    from denserradar.geometry.budget import budget_points

    return budget_points([ODOMETRY_BUDGET_KRADAR], grid, scale=cfg.budgets.scale_to_grid)[0]


def odometry_config(cfg, grid):
    """The block's :class:`~denserradar.odometry.config.OdometryConfig`: the experiment's ``odometry``
    section, with the block's budget (:func:`odometry_points` on ``grid``) unless that section sets ``points``."""
    points = cfg.odometry.points if cfg.odometry.points is not None else odometry_points(cfg, grid)
    return cfg.odometry.model_copy(update={"points": points})


def lidar_odometry_poses(gt_config, data: Path, sequences: list[str], folder: Path) -> Path:
    """Poses of the GT pipeline's LiDAR odometry for every labelled frame of ``sequences``, written as
    ``folder/<seq>.npz`` (``lidar_index``, ``poses``: LiDAR → world) unless already there."""
    from denserradar.gt.pipeline import GTPipeline
    from denserradar.io.atomic import save_npz
    from denserradar.io.dataset import open_dataset

    pipe = GTPipeline(gt_config)
    for seq in open_dataset(data, sequences=sequences):
        path = folder / f"{seq.name}.npz"
        if path.is_file():
            continue
        idx = seq.labelled_radar_indices()
        poses = np.stack([pipe.pose(seq, r) for r in idx])
        save_npz(path, compressed=False, lidar_index=np.array([seq.lidar_index_for(r) for r in idx], dtype=np.int64),
                 poses=poses)
    return folder


def odometry_block(cfg, results: Path, data: Path, clouds: dict[str, Path], test_frames: list[str], *,
                   gt: Path | None = None, quiet: bool = False):
    """Run the block on one world (``clouds``: table row → PRED_DIR) into ``results/odometry``; returns
    the :class:`~denserradar.odometry.runner.OdometryResult`. ``gt``: the world's dense GT folder; when its
    config stores the voxels' radial velocity (``gt.velocity``), every method's points are scored against it
    (per-point radial-velocity error, ``odometry --gt``)."""
    from denserradar.io.axes import find_grid
    from denserradar.io.dataset import open_dataset
    from denserradar.io.sim_truth import ego_poses_path
    from denserradar.odometry.runner import run_odometry

    folder = Path(results) / "odometry"
    ocfg = odometry_config(cfg, find_grid(data))
    sequences = sorted({f.rpartition("/")[0] for f in test_frames})
    lidar = lidar_odometry_poses(cfg.gt, data, sequences, folder / "lidar_poses")
    given = {f"LiDAR odometry ({cfg.gt.odometry})": f"file:{lidar}"}
    seqs = open_dataset(data, sequences=sequences)
    simulated = all(ego_poses_path(s.root).is_file() for s in seqs)
    return run_odometry(data, folder, dict(clouds), config=ocfg, given=given,
                        reference="truth" if simulated else f"file:{lidar}", frames=test_frames,
                        sequences=sequences, progress=not quiet, overwrite=True,
                        gt=gt if gt is not None and cfg.gt.velocity else None)


__all__ = ["ODOMETRY_BUDGET_KRADAR", "TITLE", "lidar_odometry_poses", "odometry_block", "odometry_config",
           "odometry_points"]
