"""CFAR performance, side by side with the devkit's way in the same process.

* CA cube (20 × 200 × 248, devkit window 11 × 21 × 41 − 3 × 5 × 9): ours (separable running box sums)
  vs the devkit's direct convolution (``scipy.ndimage.convolve`` with the normalised mask).
* OS cube, exact: ours (sliding rank histogram, numba) vs the devkit's per-cell loop
  (``np.quantile`` over the 9,336 training cells), timed on a subset of cells and extrapolated to the
  374,400 tested cells.
* Polar CA on a full K-Radar tensor (64 × 256 × 37 × 107, float32) including the Doppler reduction and
  point building; reference: the same with direct convolution.

Both sides get the same input (a cube built from a random exponential tensor by the devkit's
resampling, so −1 outside the field of view) and their outputs are checked equal.

Run::

    python benchmarks/bench_cfar.py            # everything (~1-2 min on 2 cores)
    python benchmarks/bench_cfar.py --quick    # smaller OS subset, no polar reference
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def timeit(fn, repeats: int):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def devkit_mask(guard, train):
    (gz, gy, gx), (tz, ty, tx) = guard, train
    mask = np.ones((2 * (gz + tz) + 1, 2 * (gy + ty) + 1, 2 * (gx + tx) + 1))
    mask[tz:tz + 2 * gz + 1, ty:ty + 2 * gy + 1, tx:tx + 2 * gx + 1] = 0
    return mask


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--os-subset", type=int, default=1500, help="cells of the per-cell OS loop timed")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if args.quick:
        args.os_subset = min(args.os_subset, 400)

    from scipy import ndimage

    from denserradar.cfar.detectors import numba_available, os_cfar
    from denserradar.cfar.kradar import DEVKIT_GUARD_CELLS_ZYX as G
    from denserradar.cfar.kradar import DEVKIT_TRAIN_CELLS_ZYX as T
    from denserradar.cfar.kradar import build_cube, devkit_normalize, devkit_threshold
    from denserradar.cfar.polar import polar_cfar_points
    from denserradar.geometry.cube import CubeGrid
    from denserradar.geometry.grid import RadarGrid

    print(f"CPU cores: {os.cpu_count()}, numba: {numba_available()}, load average: {os.getloadavg()}")
    grid = RadarGrid.kradar()
    rng = np.random.default_rng(0)
    tensor = (rng.exponential(size=grid.shape) * 1e13).astype(np.float32)
    # 300 point targets (x1000 in one Doppler bin) so that both sides have detections to agree on
    for r, e, a, d in zip(*(rng.integers(0, n, 300) for n in (256, 37, 107, 64))):
        tensor[d, r, e, a] *= 1000.0
    t0 = time.perf_counter()
    cube = build_cube(tensor, grid, CubeGrid.kradar_roi())
    print(f"cube built from the tensor (devkit resampling, incl. weights): {time.perf_counter() - t0:.2f} s, "
          f"shape {cube.shape}, {np.mean(cube == -1):.1%} invalid")
    rows = []

    # ---------------------------------------------------------------- CA cube
    norm = devkit_normalize(cube)
    mask = devkit_mask(G, T)
    n = int(mask.sum())
    alpha = n * (0.001 ** (-1 / n) - 1)

    def ref_ca():
        return norm > alpha * ndimage.convolve(norm, mask / n, mode="mirror")

    def ours_ca():
        return norm > devkit_threshold(norm, method="ca")

    ours_ca()  # warm-up
    t_ours, det_ours = timeit(ours_ca, args.repeats)
    t_ref, det_ref = timeit(ref_ca, 1)
    same = np.array_equal(det_ours, det_ref)
    rows.append(("CA cube 20x200x248", t_ref, t_ours, f"identical detections: {same} ({det_ref.sum()} cells)"))

    # ---------------------------------------------------------------- OS cube
    mz, my, mx = (g + t for g, t in zip(G, T))
    q = 1 - 0.02
    os_cfar(norm[:12, :30, :50], guard_cells=G, train_cells=T, quantile=q, mode="skip")  # JIT warm-up
    t_os, thr_os = timeit(lambda: devkit_threshold(norm, method="os"), max(1, args.repeats // 2))
    tested = [(z, y, x) for z in range(mz, cube.shape[0] - mz) for y in range(my, cube.shape[1] - my)
              for x in range(mx, cube.shape[2] - mx)]
    pick = rng.choice(len(tested), size=min(args.os_subset, len(tested)), replace=False)
    gmask = mask.astype(bool)
    t0 = time.perf_counter()
    equal = True
    for i in pick:
        z, y, x = tested[i]
        win = norm[z - mz:z + mz + 1, y - my:y + my + 1, x - mx:x + mx + 1].copy()
        win[~gmask] = -1  # the devkit's way: guard block marked -1, then selected out
        thr = np.quantile(win[np.where(win != -1.0)], q)
        equal &= bool(thr == thr_os[z, y, x])
    t_loop = (time.perf_counter() - t0) / len(pick) * len(tested)
    rows.append(("OS cube exact (numba)", t_loop, t_os,
                 f"loop timed on {len(pick)} of {len(tested)} cells, extrapolated; equal thresholds: {equal}"))

    # ---------------------------------------------------------------- polar CA
    polar_cfar_points(tensor[:, :64], RadarGrid(grid.range_m[:64], grid.arr_elevation_deg, grid.arr_azimuth_deg,
                                                grid.doppler_mps), method="ca")
    t_polar, pts = timeit(lambda: polar_cfar_points(tensor, grid, method="ca"), args.repeats)
    note = f"{len(pts)} points; target <= 0.2 s"
    t_polar_ref = float("nan")
    if not args.quick:
        pmask = devkit_mask((4, 2, 2), (8, 4, 4))
        pn = int(pmask.sum())
        palpha = pn * (0.0005 ** (-1 / pn) - 1)

        def ref_polar():
            rea = tensor.mean(axis=0, dtype=np.float64)
            thr = palpha * ndimage.convolve(rea, pmask / pn, mode="constant")
            return np.count_nonzero(rea > thr)

        t_polar_ref, n_ref = timeit(ref_polar, 1)
        note += f" (direct convolution: {n_ref})"
    rows.append(("polar CA 64x256x37x107 incl. Doppler", t_polar_ref, t_polar, note))
    t_polar_os, pts_os = timeit(lambda: polar_cfar_points(tensor, grid, method="os"), max(1, args.repeats // 2))
    rows.append(("polar OS (exact) same tensor", float("nan"), t_polar_os, f"{len(pts_os)} points; no reference"))

    print()
    print(f"{'case':<38} {'reference s':>12} {'ours s':>9} {'speed-up':>9}  notes")
    for name, ref, ours, note in rows:
        ratio = ref / ours if np.isfinite(ref) else float("nan")
        print(f"{name:<38} {ref:>12.3f} {ours:>9.4f} {ratio:>8.0f}x  {note}")


if __name__ == "__main__":
    main()
