"""Benchmark of the radar odometry on K-Radar-size clouds (50k points per frame, K-Radar's polar grid).

A synthetic static street (facades, poles, tree crowns, ground) is seen from a car driving a constant
turn at 10 m/s (every static Doppler aliased on K-Radar's ±1.93 m/s); each frame keeps the K-Radar cells
(0.46 m × 1° × 1°) that the surfaces occupy, topped up with random clutter cells to exactly 50k points,
10 % of them with a mover's random Doppler. Timed per frame (after the first) in *process CPU time*
(single-threaded: small_gicp with 1 thread, run with OMP_NUM_THREADS=1), so that a loaded shared machine
does not inflate the figures, side by side in one process:

* ego-velocity alone (tracked with the previous frame's prior; and the global aliasing search),
* the odometry's default (Doppler translation, yaw registered onto a 5-frame local map),
* the same scan to scan, the free 6-DOF small_gicp GICP variants,
* the baseline: small_gicp alone (``small_gicp.align`` GICP of two consecutive raw 50k clouds, 0.5 m
  downsampling, no Doppler).

    python benchmarks/bench_odometry.py                  # 12 frames, 50k points
    python benchmarks/bench_odometry.py --points 20000 --frames 8
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def street(rng: np.random.Generator, length_m: float = 160.0) -> np.ndarray:
    n = int(length_m * 400)
    parts = [np.c_[rng.uniform(-20, length_m, n), 9 + rng.normal(0, 0.1, n), rng.uniform(-1.5, 8, n)],
             np.c_[rng.uniform(-20, length_m, n), -11 + rng.normal(0, 0.1, n), rng.uniform(-1.5, 8, n)],
             np.c_[rng.uniform(-20, length_m, 4 * n), rng.uniform(-11, 9, 4 * n), -1.5 + rng.normal(0, 0.02, 4 * n)]]
    for x0 in rng.uniform(-20, length_m, int(length_m / 4)):
        y0 = rng.choice([-7.0, 7.0]) + rng.normal(0, 0.3)
        parts.append(np.c_[np.full(300, x0), np.full(300, y0), rng.uniform(-1.5, 6, 300)])
        parts.append(np.c_[x0 + rng.normal(0, 1.0, 600), y0 + rng.normal(0, 1.0, 600), 5 + rng.normal(0, 0.8, 600)])
    return np.concatenate(parts)


def frames(n_frames: int, n_points: int, rng: np.random.Generator, speed=10.0, yaw_rate=np.deg2rad(5.0)):
    from denserradar.geometry.grid import RadarGrid
    from denserradar.geometry.se3 import make_pose, rot_z

    grid = RadarGrid.kradar()
    world = street(rng)
    P, dt = np.eye(4), 0.1
    out, poses = [], []
    for _ in range(n_frames):
        local = (world - P[:3, 3]) @ P[:3, :3]
        idx, inside = grid.cartesian_to_cell(local)
        cells = np.unique(idx[inside], axis=0)
        if len(cells) > n_points:
            cells = cells[rng.choice(len(cells), n_points, replace=False)]
        extra = n_points - len(cells)
        clutter = np.stack([rng.integers(0, s, extra) for s in grid.spatial_shape], 1)
        cells = np.concatenate([cells, clutter])
        xyz = grid.index_to_cartesian(cells)
        u = xyz / np.maximum(np.linalg.norm(xyz, axis=1, keepdims=True), 1e-9)
        d = -u @ np.array([speed, 0.0, 0.0]) + rng.normal(0, 0.03, len(xyz))
        movers = rng.random(len(xyz)) < 0.10
        d[movers] = rng.uniform(-15, 15, movers.sum())
        out.append((xyz, grid.wrap_doppler(d)))
        poses.append(P.copy())
        P = P @ make_pose(rot_z(yaw_rate * dt), [speed * dt * np.cos(yaw_rate * dt / 2),
                                                  speed * dt * np.sin(yaw_rate * dt / 2), 0.0])
    return out, np.stack(poses), grid.doppler_span_mps


def time_odometry(data, span, truth, **reg):
    from denserradar.odometry.registration import RadarOdometry, RegistrationParams
    from denserradar.odometry.trajectory import ate

    odo = RadarOdometry(span_mps=span, registration=RegistrationParams(**reg))
    times, poses, ok = [], [], 0
    for k, (xyz, d) in enumerate(data):
        t0 = time.process_time()
        fr = odo.process(xyz, d, 0.1 * k)
        times.append(time.process_time() - t0)
        poses.append(fr.pose)
        ok += fr.registered
    return float(np.median(times[1:])), ate(np.stack(poses), truth)[0], ok / (len(data) - 1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--points", type=int, default=50_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    import small_gicp

    from denserradar.odometry.doppler import estimate_ego_velocity

    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    data, truth, span = frames(args.frames, args.points, rng)
    print(f"{args.frames} frames × {args.points} points (K-Radar grid, span {span:.3f} m/s) "
          f"built in {time.perf_counter() - t0:.1f} s; path {np.linalg.norm(truth[-1, :3, 3]):.1f} m")

    # ego-velocity alone
    tracked, searched, prior = [], [], None
    for xyz, d in data:
        t0 = time.process_time()
        e = estimate_ego_velocity(xyz, d, span_mps=span, prior_mps=prior, expected_inliers=None)
        (searched if prior is None else tracked).append(time.process_time() - t0)
        prior = e.velocity_mps
    t0 = time.process_time()
    estimate_ego_velocity(*data[1], span_mps=span)
    search_s = time.process_time() - t0
    print(f"ego-velocity, tracked (prior):     {1e3 * np.median(tracked):7.1f} ms/frame   "
          f"(last: {np.round(e.velocity_mps, 3)} m/s, truth [10, 0, 0])")
    print(f"ego-velocity, global search:       {1e3 * search_s:7.1f} ms/frame   (first frame / lost track only)")

    # baseline: small_gicp alone, consecutive raw clouds
    base = []
    for k in range(1, len(data)):
        t0 = time.process_time()
        small_gicp.align(data[k - 1][0], data[k][0], registration_type="GICP", downsampling_resolution=0.5,
                         max_correspondence_distance=1.0, num_threads=1)
        base.append(time.process_time() - t0)
    b = float(np.median(base))
    print(f"baseline small_gicp.align GICP:    {1e3 * b:7.1f} ms/frame")
    rows = [("doppler + yaw, local map (default)", {}),
            ("doppler + yaw, scan to scan", {"target": "scan"}),
            ("doppler + 3-DOF rotation, local map", {"dof": "rotation"}),
            ("free 6-DOF GICP, local map", {"translation": "free"}),
            ("free 6-DOF GICP, scan to scan", {"translation": "free", "target": "scan"})]
    print(f"\n| odometry variant | ms/frame | × small_gicp alone | ATE (m) | registered |\n|---|---:|---:|---:|---:|")
    for name, kw in rows:
        s, err, ok = time_odometry(data, span, truth, **kw)
        print(f"| {name} | {1e3 * s:.1f} | {s / b:.2f} | {err:.3f} | {100 * ok:.0f} % |")


if __name__ == "__main__":
    main()
