"""I/O benchmark: our readers against the bare library calls, side by side in one process.

1. Full-size K-Radar tensor (64 × 256 × 37 × 107, float64, MAT v5, ~520 MB) → float32:
   ``read_tensor`` vs ``scipy.io.loadmat(...)['arrDREA'].astype(np.float32)`` (target ratio ≤ 1.2),
   plus the elevation-crop read and the v7.3 (h5py) path.
2. An os2-64-sized PCD (131,072 × 9 fields): our ``read_pcd``/``write_pcd`` vs pypcd4, ASCII and binary,
   with an exactness check (decides whether to delegate to pypcd4).
3. ``--only deep``: ``denserradar info --deep`` (``io.check.check_dataset``) on K-Radar-size frames (the
   float64 v5 tensor, an ASCII os2-64 scan, a v2.0 label file each), 1 and 2 worker processes, against a
   naive single-process loop (``loadmat`` + isfinite/>=0 checks, ``read_pcd``, ``read_labels``): seconds
   per frame, MB/s, and the time a 35k-frame download would take at that rate.

Runs are alternated (ours, baseline, ours, ...) and the median is reported, files sit in the page cache
(the first, cold read is discarded), so the ratio compares decoding work, not the disk.

Usage::

    python benchmarks/bench_io.py                 # all, 5 repeats, temp files under /tmp
    python benchmarks/bench_io.py --repeats 3 --only tensor --dir /scratch
    python benchmarks/bench_io.py --only deep --frames 4     # info --deep throughput
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def timeit(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        del out
    return statistics.median(times)


def side_by_side(name: str, ours, baseline, repeats: int) -> tuple[float, float]:
    ours(), baseline()  # warm the page cache and the imports
    t_ours, t_base = [], []
    for _ in range(repeats):
        t_ours.append(timeit(ours, 1))
        t_base.append(timeit(baseline, 1))
    a, b = statistics.median(t_ours), statistics.median(t_base)
    print(f"{name:<52s} ours {a * 1e3:9.1f} ms   baseline {b * 1e3:9.1f} ms   ratio {a / b:5.2f}")
    return a, b


def bench_tensor(folder: Path, repeats: int) -> None:
    import scipy.io

    from denserradar.geometry.grid import RadarGrid
    from denserradar.io.tensor import read_tensor, write_tensor

    grid = RadarGrid.kradar()
    rng = np.random.default_rng(0)
    # float32-representable values in a float64 file, as the devkit's files hold (magnitude ~1e13).
    power = (rng.exponential(1.0, grid.shape).astype(np.float32) * np.float32(1e13)).astype(np.float64)
    path = folder / "tesseract_00001.mat"
    t0 = time.perf_counter()
    write_tensor(path, power, mat_version="v5", dtype=np.float64)
    print(f"wrote {path.stat().st_size / 1e6:.0f} MB v5 tensor in {time.perf_counter() - t0:.1f} s")
    del power

    def baseline():
        return scipy.io.loadmat(path)["arrDREA"].astype(np.float32)

    ref = baseline()
    ours_arr = read_tensor(path, grid=grid)
    assert ours_arr.dtype == np.float32 and np.array_equal(ours_arr, ref), "read_tensor differs from scipy"
    del ours_arr

    side_by_side(
        "v5 float64 -> float32, read_tensor (validated)",
        lambda: read_tensor(path, grid=grid),
        baseline,
        repeats,
    )
    side_by_side(
        "v5 float64 -> float32, read_tensor (no value check)",
        lambda: read_tensor(path, grid=grid, check_values=False),
        baseline,
        repeats,
    )
    side_by_side(
        "v5 elevation rows 9:28 of 37 vs full loadmat",
        lambda: read_tensor(path, grid=grid, elevation_rows=(9, 28)),
        baseline,
        repeats,
    )
    path73 = folder / "tesseract_00001_v73.mat"
    write_tensor(path73, ref.astype(np.float64), mat_version="v7.3", dtype=np.float64)
    del ref
    side_by_side(
        "v7.3 float64 -> float32 (h5py) vs v5 loadmat",
        lambda: read_tensor(path73, grid=grid),
        baseline,
        repeats,
    )
    side_by_side(
        "v7.3 elevation rows 9:28 vs v5 loadmat",
        lambda: read_tensor(path73, grid=grid, elevation_rows=(9, 28)),
        baseline,
        repeats,
    )
    path.unlink()
    path73.unlink()


def bench_pcd(folder: Path, repeats: int) -> None:
    import pypcd4

    from denserradar.io.pcd import read_pcd, write_pcd
    from denserradar.io.types import LIDAR_FIELDS

    rng = np.random.default_rng(1)
    n = 64 * 2048
    pts = rng.normal(0, 20, (n, 9)).astype(np.float32)
    for binary in (False, True):
        kind = "binary" if binary else "ascii"
        ours_path, ref_path = folder / f"ours_{kind}.pcd", folder / f"ref_{kind}.pcd"
        encoding = pypcd4.Encoding.BINARY if binary else pypcd4.Encoding.ASCII

        def ref_write(ref_path=ref_path, encoding=encoding):
            pypcd4.PointCloud.from_points(pts, LIDAR_FIELDS, [np.float32] * 9).save(
                str(ref_path), encoding=encoding
            )

        def our_write(ours_path=ours_path, binary=binary):
            write_pcd(ours_path, pts, binary=binary)

        side_by_side(f"PCD {kind} write {n} x 9 (ours vs pypcd4)", our_write, ref_write, repeats)
        ours = read_pcd(ours_path, drop_origin=False).points
        ref = pypcd4.PointCloud.from_path(str(ref_path)).numpy().astype(np.float32)
        print(f"  exact round trip: ours {np.array_equal(ours, pts)}, pypcd4 {np.array_equal(ref, pts)}")
        side_by_side(
            f"PCD {kind} read {n} x 9 (ours vs pypcd4)",
            lambda p=ref_path: read_pcd(p),
            lambda p=ref_path: pypcd4.PointCloud.from_path(str(p)).numpy(),
            repeats,
        )


def bench_deep(folder: Path, repeats: int, frames: int) -> None:
    import scipy.io

    from denserradar.geometry.grid import RadarGrid
    from denserradar.io.axes import write_grid
    from denserradar.io.calib import write_calibration
    from denserradar.io.check import check_dataset
    from denserradar.io.labels import read_labels, write_labels
    from denserradar.io.pcd import read_pcd, write_pcd
    from denserradar.io.tensor import TENSOR_KEY, write_tensor
    from denserradar.io.types import Box3D, Calibration, Labels

    grid = RadarGrid.kradar()
    rng = np.random.default_rng(0)
    root = folder / "kradar"
    seq = root / "1"
    write_grid(grid, root)
    write_calibration(seq / "info_calib" / "calib_radar_lidar.txt", Calibration(frame_diff=0, dx=-2.54, dy=0.3))
    (seq / "description.txt").write_text("urban,day,normal\n")
    power = (rng.exponential(1.0, grid.shape).astype(np.float32) * np.float32(1e13)).astype(np.float64)
    fields = ("x", "y", "z", "intensity", "t", "reflectivity", "ring", "ambient", "range")
    scan = rng.normal(0, 20, (131072, 9)).astype(np.float32)
    for r in range(1, frames + 1):
        write_tensor(seq / "radar_tesseract" / f"tesseract_{r:05d}.mat", power, dtype=np.float64)
        write_pcd(seq / "os2-64" / f"os2-64_{r:05d}.pcd", scan, fields)
        boxes = [Box3D(i, "Sedan", [5.0 + i, 1, 0], 0.1, [4, 2, 1.5]) for i in range(10)]
        write_labels(seq / "info_label" / f"{r:05d}_{r:05d}.txt", Labels("1", r, r, boxes, timestamp=float(r)))
    size = sum(p.stat().st_size for p in seq.rglob("*") if p.is_file())
    print(f"deep check: {frames} K-Radar-size frames, {size / 1e6:,.0f} MB (page cache warm after writing)")

    def naive():
        for r in range(1, frames + 1):
            arr = scipy.io.loadmat(seq / "radar_tesseract" / f"tesseract_{r:05d}.mat")[TENSOR_KEY].astype(np.float32)
            assert np.isfinite(arr).all() and (arr >= 0).all()
            read_pcd(seq / "os2-64" / f"os2-64_{r:05d}.pcd")
            read_labels(seq / "info_label" / f"{r:05d}_{r:05d}.txt")

    def deep(workers):
        def run():
            report = check_dataset(root, workers=workers)
            assert not report.problems, report.problems
        return run

    naive()  # warm
    for workers in (1, 2):
        ours, base = side_by_side(f"check_dataset, {workers} worker(s), {frames} frames", deep(workers), naive,
                                  repeats)
        per_frame = ours / frames
        print(f"    {per_frame:.2f} s/frame, {size / 1e6 / ours:,.0f} MB/s; 35,000 frames: "
              f"{35000 * per_frame / 3600:.1f} h at this rate (naive loop {35000 * base / frames / 3600:.1f} h)")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--dir", type=Path, default=None, help="scratch folder (default: a temp dir)")
    parser.add_argument("--only", choices=["tensor", "pcd", "deep"], default=None)
    parser.add_argument("--frames", type=int, default=4, help="K-Radar-size frames of the deep check")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        folder = Path(tmp)
        if args.only in (None, "tensor"):
            bench_tensor(folder, args.repeats)
        if args.only in (None, "pcd"):
            bench_pcd(folder, args.repeats)
        if args.only in (None, "deep"):
            bench_deep(folder, args.repeats, args.frames)


if __name__ == "__main__":
    main()
