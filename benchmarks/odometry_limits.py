"""What limits DenserRadar's ego velocity at 1940 points (issue 25): polar CA-CFAR's clouds cut down to what a
LiDAR-supervised sub-cell detector hands the odometry, and the odometry run on each.

    python benchmarks/odometry_limits.py runs/demo --worlds unseen_clear,unseen_snow --points 1940

Two measured properties of DenserRadar's top-``points`` cloud are candidate causes of its ego-velocity error
(``benchmarks/odometry.md``, "What still limits ..."): it holds few *native cells* (one Doppler measurement
each; ~350 per 1940 points) and those cells sit in the elevation rows the model was trained on (the LiDAR's
field of view, ``train.data.elevation_rows`` of the experiment). This script builds, per test world, clouds
from the polar CA-CFAR's points (one point per native cell by construction, every row of the radar) that
share one or both properties and nothing else:

* ``CFAR, DR rows``: only the points in the training elevation rows, then the top ``points`` by score;
* ``CFAR, DR cell count``: the top ``points``, then a random subset of as many points as DenserRadar
  (seed 0's paper read-out) has native cells on that frame (seeded per frame, ``--seed``);
* ``CFAR, DR rows + cell count``: both;
* ``CFAR, DR cells' rows``: the top ``points``, then per elevation row a random subset of as many points as
  DenserRadar has native cells in that row on that frame (all of the row's when it has fewer): the count and
  the elevation distribution of DenserRadar's cells, CFAR's azimuths, ranges and Doppler values.

and runs the experiment's odometry (tracked, the current estimator, ``--points``) on them beside DenserRadar's
own clouds (paper and coverage read-outs, every seed) and the full CFAR cloud. Printed per method: ATE,
ego-velocity RMSE and its x / y / z parts against the reference, the mean native cells per frame that reach the
velocity fit, and their elevation std. If the reduced CFAR clouds land where DenserRadar's are, the two
properties account for its error. The derived clouds are written into a scratch folder (``--work``), removed
at the end unless named.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from denserradar.odometry.runner import top_points

CFAR = "ca_cfar_polar"


def data_of(out: Path, world: str) -> Path:
    return out / "data" if world == "train" else out / "worlds" / world / "data"


def training_rows(out: Path) -> tuple[int, int] | None:
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    rows = ((cfg.get("train") or {}).get("data") or {}).get("elevation_rows")
    return (int(rows[0]), int(rows[1])) if rows else None


def native_cells(xyz: np.ndarray, grid) -> np.ndarray:
    """``(M, 3)`` the distinct native cells (range, elevation, azimuth indices) of the points inside the grid."""
    cells, inside = grid.cartesian_to_cell(np.asarray(xyz, dtype=np.float64))
    return np.unique(cells[inside], axis=0)


def cell_stats(pset, keys, grid, points: int) -> tuple[dict, dict, float, float]:
    """``({key: native cells in the top points}, {key: (E,) of them per elevation row}, mean cells per frame,
    elevation std of the cells (deg))``."""
    counts, per_row, elev = {}, {}, []
    n_rows = grid.spatial_shape[1]
    for key in keys:
        arr = pset.load_columns(key, ("x", "y", "z"))
        scores = pset.load_scores(key)
        cells = native_cells(top_points(arr, scores, points), grid)  # what the odometry takes
        counts[key] = len(cells)
        per_row[key] = np.bincount(cells[:, 1], minlength=n_rows)
        elev.append(grid.elevation_deg[cells[:, 1]])
    e = np.concatenate(elev) if elev else np.zeros(0)
    return (counts, per_row, float(np.mean(list(counts.values()))),
            float(np.std(e)) if e.size else float("nan"))


def write_reduced(src, dst: Path, keys, grid, points: int, *, rows=None, cells_of=None, rows_of=None,
                  seed: int = 0) -> None:
    """A copy of PRED_DIR ``src`` (every column) with each frame's points reduced as the module docstring says."""
    from denserradar.io import predictions

    info = {k: v for k, v in src.info.items() if k not in ("columns", "frame")}
    predictions.write_columns(dst, **{**info, "method": info.get("method", "unknown"),
                                      "score_description": info.get("score_description", "score")})
    for i, key in enumerate(keys):
        arr = np.asarray(src.load_array(key), dtype=np.float32)
        scores = src.load_scores(key)
        if rows is not None:
            cells, inside = grid.cartesian_to_cell(arr[:, :3].astype(np.float64))
            keep = inside & (cells[:, 1] >= rows[0]) & (cells[:, 1] < rows[1])
            arr, scores = arr[keep], scores[keep]
        order = np.argsort(-scores, kind="stable")[:points]
        arr = arr[order]
        rng = np.random.default_rng([seed, i])
        if cells_of is not None and len(arr) > cells_of[key]:
            arr = arr[np.sort(rng.choice(len(arr), cells_of[key], replace=False))]
        if rows_of is not None:
            row = grid.cartesian_to_cell(arr[:, :3].astype(np.float64))[0][:, 1]
            keep = [rng.choice(np.flatnonzero(row == e), min(int(n), int(np.sum(row == e))), replace=False)
                    for e, n in enumerate(rows_of[key]) if n]
            arr = arr[np.sort(np.concatenate(keep))] if keep else arr[:0]
        predictions.write_frame(dst, key, arr, write_pcd=False)


def axis_rmse(method_dir: Path) -> np.ndarray:
    rows = list(csv.DictReader(open(method_dir / "frames.csv")))
    v = np.array([[float(r[k]) for k in ("vx", "vy", "vz")] for r in rows])
    ref = np.array([[float(r[k]) for k in ("ref_vx", "ref_vy", "ref_vz")] for r in rows])
    ok = np.all(np.isfinite(v), axis=1) & np.all(np.isfinite(ref), axis=1)
    return np.sqrt(np.mean((v[ok] - ref[ok]) ** 2, axis=0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="an experiment or demo folder with a polar CA-CFAR and DenserRadar's clouds")
    ap.add_argument("--worlds", default=None, help="comma-separated test worlds (default: every one)")
    ap.add_argument("--points", type=int, default=1940)
    ap.add_argument("--reference", default="denserradar__s0", help="the DenserRadar cloud whose cells are matched")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    from denserradar.io import predictions
    from denserradar.io.axes import find_grid
    from denserradar.odometry.config import OdometryConfig
    from denserradar.odometry.runner import _safe, run_odometry

    out = Path(args.out)
    rows = training_rows(out)
    worlds = args.worlds.split(",") if args.worlds else sorted(p.name for p in (out / "pred").iterdir()
                                                               if data_of(out, p.name).exists())
    work = Path(args.work or tempfile.mkdtemp(prefix="odometry_limits_"))
    results = {}
    print(f"training elevation rows {rows}; {args.points} points per frame; cell count matched to {args.reference}")
    print("| world | cloud | ATE (m) | velocity RMSE (m/s) | x / y / z (m/s) | native cells / frame | elevation std (°) |")
    print("|---|---|---:|---:|---|---:|---:|")
    try:
        for world in worlds:
            data = data_of(out, world)
            grid = find_grid(data)
            pred = out / "pred" / world
            meta = out / "results" / world / "odometry" / "meta.json"
            frames = json.loads(meta.read_text()).get("frames") if meta.exists() else None
            cfar = predictions.open_predictions(CFAR, pred / CFAR)
            ref = predictions.open_predictions(args.reference, pred / args.reference)
            keys = sorted(set(cfar.frames()) & set(ref.frames()), key=lambda k: (k.sequence, k.radar_index))
            cells_of, rows_of, _, _ = cell_stats(ref, keys, grid, args.points)
            methods = {p.name: p for p in sorted(pred.iterdir())
                       if p.is_dir() and (p.name.startswith("denserradar") or p.name == CFAR)}
            for label, kw in {"CFAR, DR rows": {"rows": rows},
                              "CFAR, DR cell count": {"cells_of": cells_of},
                              "CFAR, DR rows + cell count": {"rows": rows, "cells_of": cells_of},
                              "CFAR, DR cells' rows": {"rows_of": rows_of}}.items():
                dst = work / world / "clouds" / _safe(label)
                write_reduced(cfar, dst, keys, grid, args.points, seed=args.seed, **kw)
                methods[label] = dst
            dest = work / world / "odometry"
            run_odometry(data, dest, methods, config=OdometryConfig(points=args.points), progress=False,
                         figure=False, overwrite=True, frames=frames)
            summary = json.loads((dest / "summary.json").read_text())["methods"]
            results[world] = {}
            for name, path in methods.items():
                s = summary[name]
                _, _, n_cells, el_std = cell_stats(predictions.open_predictions(name, path), keys, grid, args.points)
                xyz = axis_rmse(dest / _safe(name))
                results[world][name] = {"ate_m": s["ate_m"], "velocity_rmse_mps": s["velocity_rmse_mps"],
                                        "axis_rmse_mps": xyz.tolist(), "cells_per_frame": n_cells,
                                        "elevation_std_deg": el_std}
                print(f"| {world} | {name} | {s['ate_m']:.3f} | {s['velocity_rmse_mps']:.3f} | "
                      f"{xyz[0]:.3f} / {xyz[1]:.3f} / {xyz[2]:.3f} | {n_cells:.0f} | {el_std:.1f} |", flush=True)
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
