"""Cube CFAR and the −1 cells: the devkit's loader (−1 → 0, default) against the CFAR's own mean-fill.

On the K-Radar ROI cube (20 × 200 × 248) with the devkit's field-of-view pattern (cells outside the
tensor's span are −1; CubeResampler on K-Radar's grid), exponential noise (mean 1e13) and point targets,
count CA- and OS-CFAR detections under both conventions and check that every mean-fill detection is
also a loader detection.

    PYTHONPATH=src python benchmarks/bench_cube_invalid.py [--seed 0] [--targets 300]
"""

from __future__ import annotations

import argparse

import numpy as np

from denserradar.cfar.kradar import CubeCFARParams, cube_cfar_points, cube_resampler
from denserradar.geometry.cube import CubeGrid
from denserradar.geometry.grid import RadarGrid


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--targets", type=int, default=300)
    args = ap.parse_args()
    roi = CubeGrid.kradar_roi()
    valid = cube_resampler(RadarGrid.kradar(), roi).valid
    rng = np.random.default_rng(args.seed)
    cube = rng.exponential(size=roi.shape) * 1e13
    idx = np.flatnonzero(valid.ravel())
    cube.ravel()[rng.choice(idx, args.targets, replace=False)] *= rng.uniform(5, 50, args.targets)
    cube[~valid] = -1.0
    print(f"cube {roi.shape}, {100 * (~valid).mean():.1f} % cells outside the field of view (−1)")
    for method in ("ca", "os"):
        zero = cube_cfar_points(cube, roi, method=method)
        mean = cube_cfar_points(cube, roi, method=method, params=CubeCFARParams(invalid="mean_fill"))
        key = lambda p: {tuple(np.round(r[:3], 3)) for r in p}  # noqa: E731
        contained = key(mean) <= key(zero)
        print(f"{method.upper()}-CFAR: loader (−1 → 0) {len(zero)} detections, mean-fill {len(mean)}; "
              f"mean-fill ⊆ loader: {contained}")


if __name__ == "__main__":
    main()
