"""Which Doppler estimate of a cell serves radar odometry best: the same cells (one PRED_DIR's points),
their radial velocity re-derived from the tensor as the peak bin, the circular power-weighted mean and
the linear power-weighted mean, each run through ``denserradar odometry`` against the simulator's truth.

    python benchmarks/odometry_doppler_column.py DATA PRED_DIR [--points 1940] [--work /tmp/dopcol]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("pred")
    ap.add_argument("--points", type=int, default=1940)
    ap.add_argument("--work", default="/tmp/odometry_doppler_column")
    args = ap.parse_args(argv)
    from denserradar.io.kradar import open_dataset
    from denserradar.io.predictions import open_predictions, write_columns, write_frame
    from denserradar.odometry.config import OdometryConfig
    from denserradar.odometry.runner import run_odometry

    seqs = {s.name: s for s in open_dataset(args.data)}
    src = open_predictions("source", args.pred)
    work = Path(args.work)
    preds = {}
    for how in ("argmax", "circular", "weighted"):
        dst = work / how
        write_columns(dst, method=f"cells of {args.pred}, doppler {how}", score_description="as the source")
        for k in src.frames():
            seq = seqs[k.sequence]
            arr = src.load_array(k).astype(np.float64)
            cells, _ = seq.grid.cartesian_to_cell(arr[:, :3])
            power = seq.read_radar(k.radar_index).power
            arr[:, 4] = seq.grid.radial_velocity(power[:, cells[:, 0], cells[:, 1], cells[:, 2]], how)
            write_frame(dst, k, arr.astype(np.float32), write_pcd=False)
        preds[how] = dst
    res = run_odometry(args.data, work / "odometry", preds, config=OdometryConfig(points=args.points), progress=False)
    print(res.table)


if __name__ == "__main__":
    main()
