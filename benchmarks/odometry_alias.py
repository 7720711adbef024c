"""Two of the ego-velocity estimator's changes, before and after (issue 25), on an experiment's clouds.

    python benchmarks/odometry_alias.py runs/demo --worlds unseen_clear,unseen_snow --points 1940
    python benchmarks/odometry_alias.py runs/allweather --compare cells --points 1940

``--compare alias`` (default): the aliasing search that counts points within the threshold (no hysteresis, no
motion gate: the estimator before 2026-12-25) against the one that scores the truncated residual cost and keeps
the track's alias unless the search is clearly better. ``--compare cells``: every point one vote against one
vote per native cell (``weight_cell_repeats``: a Doppler column that varies inside a native cell, a cube CFAR's
resampled points or a velocity head's sub-cells, weighs each point 1 / its cell's points).

For every test world of the experiment folder (``OUT/pred/<world>/<run>``, ``OUT/worlds/<world>/data``) and
every method, both estimators run on the same clouds and frames (the experiment's: the training world ``train``
is scored on its held-out frames); the table prints ATE, ego-velocity RMSE,
registration recall and the frames whose velocity is more than half a Doppler span off the reference (a
wrong alias), side by side, and the ratio new ÷ old of the ATE. Nothing is cached: each run writes into a
scratch folder (``--work``) that is removed at the end.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

COMPARISONS = {
    "alias": {"count (before)": {"alias_search": "count", "alias_switch_margin": None, "max_accel_mps2": None},
              "cost + hysteresis (now)": {}},
    "cells": {"one vote per point (before)": {"weight_cell_repeats": False},
              "one vote per native cell (now)": {}},
}


def methods_of(out: Path, world: str) -> tuple[dict[str, Path], list[str] | None]:
    """``({method name: PRED_DIR}, frames)`` as the experiment's odometry block ran them (its meta.json: the
    training world's held-out frames only), else the prediction folders of the world and every frame."""
    meta = out / "results" / world / "odometry" / "meta.json"
    if meta.exists():
        m = json.loads(meta.read_text())
        return {name: Path(p) for name, p in m["methods"].items() if Path(p).exists()}, m.get("frames")
    return {p.name: p for p in sorted((out / "pred" / world).iterdir()) if p.is_dir()}, None


def data_of(out: Path, world: str) -> Path:
    """The dataset of a world: ``OUT/worlds/<world>/data``, the training world's ``OUT/data``."""
    return out / "data" if world == "train" else out / "worlds" / world / "data"


def wrong_alias_frames(method_dir: Path, span_mps: float) -> tuple[int, int]:
    rows = list(csv.DictReader(open(method_dir / "frames.csv")))
    bad = 0
    for r in rows:
        v = np.array([float(r[k]) for k in ("vx", "vy", "vz")])
        ref = np.array([float(r[k]) for k in ("ref_vx", "ref_vy", "ref_vz")])
        bad += bool(np.all(np.isfinite(v)) and np.linalg.norm(v - ref) > span_mps / 2)
    return bad, len(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="an experiment or demo folder")
    ap.add_argument("--worlds", default=None, help="comma-separated test worlds (default: every one)")
    ap.add_argument("--points", type=int, default=1940)
    ap.add_argument("--only", default=None, help="comma-separated substrings of the method names to keep")
    ap.add_argument("--work", default=None)
    ap.add_argument("--json", default=None, help="write the numbers here")
    ap.add_argument("--compare", choices=sorted(COMPARISONS), default="alias", help="which change (see above)")
    args = ap.parse_args(argv)
    estimators = COMPARISONS[args.compare]

    from denserradar.odometry.config import OdometryConfig
    from denserradar.odometry.runner import _safe, run_odometry  # _safe: the method's folder name in OUT

    out = Path(args.out)
    worlds = args.worlds.split(",") if args.worlds else sorted(p.name for p in (out / "pred").iterdir()
                                                               if data_of(out, p.name).exists())
    work = Path(args.work or tempfile.mkdtemp(prefix="odometry_alias_"))
    results = {}
    print(f"| world | method | ATE (m) before / now | ÷ | velocity RMSE (m/s) before / now | reg. recall before / now "
          f"| wrong-alias frames before / now |")
    print("|---|---|---|---:|---|---|---|")
    try:
        for world in worlds:
            data = data_of(out, world)
            preds, frames = methods_of(out, world)
            if args.only:
                keep = args.only.split(",")
                preds = {k: v for k, v in preds.items() if any(s in k for s in keep)}
            span = None
            per = {}
            for i, (label, over) in enumerate(estimators.items()):
                cfg = OdometryConfig(points=args.points, **over)
                dest = work / world / f"estimator{i}"
                t0 = time.perf_counter()
                run_odometry(data, dest, preds, config=cfg, progress=False, figure=False, overwrite=True,
                             frames=frames)
                seconds = time.perf_counter() - t0
                meta = json.loads((dest / "meta.json").read_text())
                span = meta.get("doppler_span_mps") or span
                summary = json.loads((dest / "summary.json").read_text())["methods"]
                for name, s in summary.items():
                    per.setdefault(name, {})[label] = {
                        "ate_m": s["ate_m"], "velocity_rmse_mps": s["velocity_rmse_mps"],
                        "registration_recall": s["registration_recall"],
                        "wrong_alias_frames": wrong_alias_frames(dest / _safe(name), span)}
                per.setdefault("_seconds", {})[label] = seconds
            results[world] = per
            before, now = estimators
            for name, r in per.items():
                if name.startswith("_"):
                    continue
                a, b = r[before], r[now]
                ratio = b["ate_m"] / a["ate_m"] if a["ate_m"] else float("nan")
                print(f"| {world} | {name} | {a['ate_m']:.3f} / {b['ate_m']:.3f} | {ratio:.2f} | "
                      f"{a['velocity_rmse_mps']:.3f} / {b['velocity_rmse_mps']:.3f} | "
                      f"{a['registration_recall']:.0%} / {b['registration_recall']:.0%} | "
                      f"{a['wrong_alias_frames'][0]} / {b['wrong_alias_frames'][0]} of {b['wrong_alias_frames'][1]} |")
            sec = per["_seconds"]
            print(f"| {world} | (seconds, every method) | {sec[before]:.1f} / {sec[now]:.1f} | | | | |")
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
