"""Benchmark of the dense GT pipeline on OS2-64-size scans (64 × 2048 rays), t = 10, K-Radar's grid.

Measures the whole pipeline except reading the 4D radar tensor (an in-memory K-Radar-size tensor is
gated instead), frames processed in order with the per-scan cache, and prints each stage's time, for
today's pipeline (loam-icp, no weather filter, no quality signals) and the new default (DROR on,
quality signals, ``--odometry``) side by side in the same process. ``--baseline-frames N`` also times the uncached
pipeline (every frame recomputes its 21 scans).

    python benchmarks/bench_gt.py                       # 30 frames, t = 10: today's pipeline vs the new default
    python benchmarks/bench_gt.py --frames 10 --workers 2 --data /tmp/gt_bench_data
    python benchmarks/bench_gt.py --frames 10 --workers 2 --weather heavysnow   # the same street in heavy snow
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def make_data(root: Path, n_frames: int, columns: int, weather: str = "clear") -> Path:
    """Write (once) a street world of ``n_frames`` scans on K-Radar's grid; returns the dataset root.

    ``weather = heavysnow``: the simulator's heavy-snow LiDAR model (particle probability, mean particle
    range and dropout of ``SynthConfig().weather_for("heavysnow")``) on the same street."""
    import sys

    from denserradar.geometry.grid import RadarGrid

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' street world
    from gt_world import street_world, write_world

    if weather != "clear":
        root = root.with_name(f"{root.name}_{weather}")
    marker = root / f".bench_{n_frames}_{columns}"
    if marker.is_file():
        return root
    t0 = time.perf_counter()
    world = street_world(n_frames=n_frames, n_columns=columns)
    if weather != "clear":
        from denserradar.synth.config import SynthConfig

        w = SynthConfig().weather_for(weather)
        world.particle_probability = w.lidar_particle_probability
        world.particle_mean_range_m = w.lidar_particle_mean_range_m
        world.dropout_probability = w.lidar_dropout_probability
    write_world(world, root, "1", grid=RadarGrid.kradar(), write_radar=False)
    marker.write_text("ok\n")
    print(f"wrote {n_frames} scans in {time.perf_counter() - t0:.1f} s")
    return root


def run_frames(sequence, cfg, radar_indices, power, *, cached: bool) -> tuple[float, float, list, float, int]:
    """Wall and CPU seconds of the frames (in order, per-scan cache on), the frames, and the CPU seconds of the
    sequence's quality signals with the number of scans they covered (0, 0 uncached)."""
    from denserradar.gt.pipeline import GTPipeline

    pipe = GTPipeline(cfg)
    frames = []
    if cached:  # warm-up: the first frame prepares the 2t + 1 scans of its window; steady state after
        pipe.process_frame(sequence, radar_indices[0], radar_power=power, with_quality=False)
        radar_indices = radar_indices[1:]
    t0 = time.perf_counter()
    c0 = time.process_time()
    for r in radar_indices:
        if not cached:
            pipe = GTPipeline(cfg)  # fresh caches: all 21 scans of the window recomputed
        frames.append(pipe.process_frame(sequence, r, radar_power=power, with_quality=False))
        pipe.evict(sequence, r)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    q_cpu, q_scans = 0.0, 0
    if cached:  # the per-sequence quality signals (backward odometry, thickness, misfit): once per sequence
        c1 = time.process_time()
        pipe.quality_signals(sequence)
        q_cpu, q_scans = time.process_time() - c1, len(pipe.state(sequence).poses)
    return wall, cpu, frames, q_cpu, q_scans


def configs(args):
    """Today's pipeline (before issue 16: loam-icp, no weather filter, no quality signals) and the new default
    (weather filter on as for a snowy sequence, quality signals; ``--odometry``)."""
    from denserradar.gt.config import GTConfig

    today = GTConfig(window=args.window, odometry="loam-icp", gate=args.gate, weather_filter={"enabled": "off"},
                     quality={"backward_check": False, "thickness_every": 0, "misfit_window": 0})
    snowy = args.weather != "clear"  # the default's "auto" turns the filter on for a snowy description.txt
    new = GTConfig(window=args.window, odometry=args.odometry, gate=args.gate,
                   weather_filter={"enabled": "on" if snowy else "off"})
    return [("before issue 16 (loam-icp, no filter, no quality)", today),
            (f"default ({args.odometry}, {'DROR on' if snowy else 'no filter'}, quality signals)", new)]


def time_filters(sequence, frames) -> None:
    """CPU ms per scan of DROR with the k-d tree and on the range image, and whether they agree."""
    from denserradar.gt.weather import (
        azimuth_resolution_from_rings,
        dror_outliers,
        dror_outliers_organised,
        elevation_resolution_from_rings,
    )

    cpu = {"k-d tree": 0.0, "range image": 0.0}
    differ = removed = 0
    for r in frames:
        scan = sequence.read_lidar(sequence.lidar_index_for(r))
        xyz = scan.xyz.astype(np.float64)
        has = np.einsum("ij,ij->i", xyz, xyz) > 0.25
        xyz, ring = xyz[has], scan.field("ring")[has]
        column = azimuth_resolution_from_rings(xyz, ring, 0.35)
        alpha = max(column, elevation_resolution_from_rings(xyz, ring, 0.0))
        c0 = time.process_time()
        tree = dror_outliers(xyz, azimuth_resolution_deg=alpha)
        c1 = time.process_time()
        image = dror_outliers_organised(xyz, ring, azimuth_resolution_deg=alpha, column_step_deg=column)
        c2 = time.process_time()
        cpu["k-d tree"] += c1 - c0
        cpu["range image"] += c2 - c1
        differ += int((tree != image).sum())
        removed += int(tree.sum())
    n = len(frames)
    print(f"DROR per scan (CPU ms): k-d tree {1000 * cpu['k-d tree'] / n:.1f}, range image "
          f"{1000 * cpu['range image'] / n:.1f} ({cpu['k-d tree'] / max(cpu['range image'], 1e-9):.1f}x); "
          f"{removed / n:.0f} removed per scan, {differ} points differ over {n} scans")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30, help="frames to time (after t warm-up scans)")
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--columns", type=int, default=2048)
    ap.add_argument("--odometry", default="loam-icp", help="the new default's odometry")
    ap.add_argument("--gate", default="top30")
    ap.add_argument("--baseline-frames", type=int, default=0, help="also time the uncached pipeline on this many")
    ap.add_argument("--data", type=Path, default=Path("/tmp/denserradar_gt_bench"))
    ap.add_argument("--workers", type=int, default=1, help="also time run_gt with 1 and this many processes")
    ap.add_argument("--weather", default="clear", choices=["clear", "heavysnow", "rain"],
                    help="heavysnow / rain: the simulator's particle model on the same street (data in DATA_<weather>)")
    ap.add_argument("--blas-threads", type=int, default=1,
                    help="numpy BLAS threads (1: as the CLI and its workers run; 0: the library default, which spin-waits)")
    args = ap.parse_args(argv)
    if args.blas_threads > 0:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=args.blas_threads, user_api="blas")
    print(f"BLAS threads {args.blas_threads or 'default'}, load average {os.getloadavg()}")

    from denserradar.geometry.grid import RadarGrid
    from denserradar.gt.config import GTConfig
    from denserradar.io.kradar import open_dataset

    t = args.window
    n_total = args.frames + 2 * t
    args.data = make_data(args.data, n_total, args.columns, args.weather)
    sequence = open_dataset(args.data)[0]
    frames = sequence.labelled_radar_indices()[:n_total]
    grid = RadarGrid.kradar()
    power = np.random.default_rng(0).exponential(1e12, grid.shape).astype(np.float32)
    n_points = len(sequence.read_lidar(sequence.lidar_index_for(frames[0])))
    print(f"scan points: {n_points:,} (64 × {args.columns} rays); window t = {t}; gate {args.gate}; "
          f"GT grid {grid.upsampled(2).spatial_shape}")
    timed = frames[t:t + args.frames + 1]  # frames k = t … t + frames in order (the first t scans: warm-up)
    time_filters(sequence, frames[:5])
    for name, cfg in configs(args):
        wall, cpu, out, q_cpu, q_scans = run_frames(sequence, cfg, timed, power, cached=True)
        stages: dict[str, float] = {}
        for f in out:
            for k, v in f.timings.items():
                stages[k] = stages.get(k, 0.0) + v
        print(f"\n== {name}")
        print(f"{'stage':<26}{'ms / frame':>12}")
        for k in sorted(stages, key=lambda k: -stages[k]):
            print(f"{k:<26}{1000 * stages[k] / len(out):>12.1f}")
        read = stages.get("scan_read_lidar", 0.0)
        print(f"{'whole pipeline':<26}{1000 * wall / len(out):>12.1f}   -> {len(out) / wall:.2f} frames/s wall "
              f"({len(out) / max(wall - read, 1e-9):.2f} without reading the LiDAR); CPU {1000 * cpu / len(out):.0f} "
              f"ms/frame -> {len(out) / cpu:.2f} frames/s per busy core")
        if q_scans:  # a frame costs one scan's share of them in a long sequence
            per_scan = q_cpu / q_scans
            print(f"quality signals: CPU {1000 * q_cpu:.0f} ms for the {q_scans} scans = {1000 * per_scan:.0f} ms per scan; "
                  f"frame + quality: {1000 * (cpu / len(out) + per_scan):.0f} ms CPU -> "
                  f"{1 / (cpu / len(out) + per_scan):.2f} frames/s per busy core")
        if args.baseline_frames:
            _, bc, _, _, _ = run_frames(sequence, cfg, timed[: args.baseline_frames], power, cached=False)
            print(f"uncached: CPU {1000 * bc / args.baseline_frames:.0f} ms/frame "
                  f"(cached is {bc / args.baseline_frames / (cpu / len(out)):.1f}x faster)")
        occ = np.mean([f.counts["occupied"] for f in out])
        pts = np.mean([f.counts["stitched_points"] for f in out])
        print(f"mean occupied voxels {occ:,.0f}, mean stitched points in the field of view {pts:,.0f}")
        if args.workers > 1:
            import shutil
            import tempfile

            from denserradar.gt.runner import run_gt

            for workers in (1, args.workers):
                out_dir = Path(tempfile.mkdtemp(prefix="gt_bench_"))
                cfg_none = GTConfig.model_validate({**cfg.model_dump(), "gate": "none"})
                summary = run_gt(cfg_none, args.data, out_dir, workers=workers, progress=False, min_task_frames=10)
                done = sum(f.status == "done" for f in summary.frames)
                print(f"run_gt --workers {workers} (gate none, LiDAR reading included, every frame): "
                      f"{done / summary.seconds:.2f} frames/s ({done} frames in {summary.seconds:.1f} s)")
                shutil.rmtree(out_dir)


if __name__ == "__main__":
    main()
