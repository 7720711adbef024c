"""Where each detector's ego-velocity error comes from: one frame at a time, with the *true* velocity as the
unwrapping prior (so tracking plays no part), on a simulated world with ``sim_truth/ego_poses.npz``.

Per method (top ``POINTS`` points by score per frame, as ``denserradar odometry --points``): points and the
native radar cells they fall in (repetition), the share of points whose Doppler is within 0.25 m/s of the
true static radial velocity, the share inside a labelled box, the cells' Doppler SNR (peak bin over the
median bin, dB: ~7 dB is a cell of pure noise with 16 bins), and the ego-velocity error (RMSE, per-axis RMSE
and mean = bias, mean NEES against the estimator's covariance: 3 when calibrated) with every point a
measurement and with repeated per-cell Doppler collapsed (``estimate_ego_velocity(..., grid=grid)``).

    python benchmarks/odometry_doppler_sources.py DATA POINTS NAME=PRED_DIR [NAME=PRED_DIR ...] [--sequence S]
"""

from __future__ import annotations

import argparse

import numpy as np

from denserradar.geometry.se3 import transform_points
from denserradar.gt.split import STATIC, points_in_boxes
from denserradar.io.axes import find_grid
from denserradar.io.kradar import open_dataset
from denserradar.io.predictions import open_predictions
from denserradar.odometry.doppler import estimate_ego_velocity, wrap  # wrap: geometry.grid.wrap_to_span
from denserradar.odometry.runner import frame_times, radar_poses, top_points
from denserradar.odometry.trajectory import velocities_from_poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("points", type=int)
    ap.add_argument("preds", nargs="+", help="NAME=PRED_DIR")
    ap.add_argument("--sequence", default=None, help="default: every sequence the first method has")
    a = ap.parse_args()
    grid = find_grid(a.data)
    span = grid.doppler_span_mps
    preds = dict(p.split("=", 1) for p in a.preds)
    sets = {n: open_predictions(n, p) for n, p in preds.items()}
    first = next(iter(sets.values()))
    names = [a.sequence] if a.sequence else sorted({k.sequence for k in first.frames()})
    for seq in open_dataset(a.data, sequences=names):
        idx_all = seq.labelled_radar_indices()
        v_true = dict(zip(idx_all, velocities_from_poses(frame_times(seq, idx_all), radar_poses("truth", seq, idx_all))))
        snr_cache: dict[int, np.ndarray] = {}
        print(f"sequence {seq.name}: mean speed {np.mean([np.linalg.norm(v) for v in v_true.values()]):.2f} m/s")
        for name, ps in sets.items():
            keys = [k for k in ps.frames() if k.sequence == seq.name]
            acc: dict[str, list] = {}
            for k in keys:
                arr = top_points(ps.load_columns(k, ("x", "y", "z", "doppler")), ps.load_scores(k), a.points)
                xyz, dop = arr[:, :3], arr[:, 3]
                v = v_true[k.radar_index]
                u = xyz / np.maximum(np.linalg.norm(xyz, axis=1, keepdims=True), 1e-9)
                static = np.abs(wrap(dop + u @ v, span)) <= 0.25
                cell, _ = grid.cartesian_to_cell(xyz)
                if k.radar_index not in snr_cache:
                    p = np.asarray(seq.read_radar(k.radar_index).power, np.float64)
                    snr_cache[k.radar_index] = 10 * np.log10(p.max(0) / np.median(p, 0))
                snr = snr_cache[k.radar_index][cell[:, 0], cell[:, 1], cell[:, 2]]
                boxes = seq.read_labels(k.radar_index).boxes
                inbox = points_in_boxes(transform_points(seq.calibration.radar_to_lidar, xyz), boxes) != STATIC
                acc.setdefault("n", []).append(len(xyz))
                acc.setdefault("cells", []).append(len(np.unique(np.ravel_multi_index(cell.T, grid.spatial_shape))))
                acc.setdefault("static", []).append(static.mean())
                acc.setdefault("inbox", []).append(inbox.mean())
                acc.setdefault("snr", []).append(np.median(snr))
                for tag, g in (("points", None), ("cells", grid)):
                    e = estimate_ego_velocity(xyz, dop, span_mps=span, prior_mps=v, grid=g)
                    err = e.velocity_mps - v if e.ok else np.full(3, np.nan)
                    acc.setdefault("err_" + tag, []).append(err)
                    acc.setdefault("nees_" + tag, []).append(err @ np.linalg.solve(e.covariance, err) if e.ok else np.nan)
            m = {k: np.asarray(v, float) for k, v in acc.items()}
            print(f"  {name}: {len(keys)} frames, {m['n'].mean():.0f} points on {m['cells'].mean():.0f} native cells "
                  f"(x{(m['n'] / m['cells']).mean():.2f}); static-consistent Doppler {m['static'].mean():.3f}; "
                  f"in a box {m['inbox'].mean():.3f}; cell peak/median {m['snr'].mean():.1f} dB")
            for tag in ("points", "cells"):
                e = m["err_" + tag]
                print(f"     every {tag[:-1]:5s} one measurement: RMSE {np.sqrt(np.nanmean(np.sum(e ** 2, 1))):.4f} m/s, "
                      f"per axis {np.sqrt(np.nanmean(e ** 2, 0)).round(4).tolist()}, bias {np.nanmean(e, 0).round(4).tolist()}, "
                      f"NEES {np.nanmean(m['nees_' + tag]):.1f}")


if __name__ == "__main__":
    main()
