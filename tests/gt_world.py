"""Tiny synthetic LiDAR worlds with known answers, for the GT tests and ``benchmarks/bench_gt.py`` (test-only).

A flat ground plane plus oriented boxes (static buildings and labelled moving objects) ray-cast by an
OS2-64-like spinning LiDAR (rings × columns) that drives along a known trajectory. Written in K-Radar's
layout with :class:`~denserradar.io.kradar.KRadarWriter`, plus the simulator's ``sim_truth/`` extras
(``ego_poses.npz``), so the real reader and pipeline run on it. (The full radar simulator is
``denserradar synth``; this is the minimal world the GT tests need.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from denserradar.geometry.grid import RadarGrid
from denserradar.geometry.se3 import Calibration, invert, make_pose, rot_z
from denserradar.io.types import LIDAR_FIELDS, Box3D, Labels, LidarScan, RadarFrame
from denserradar.synth.raycast import _box_hits


@dataclass
class WorldBox:
    """An oriented box in the world: ``center_m`` at frame 0, moving by ``velocity_m_per_frame``.

    ``track_id`` None = static scenery (not labelled)."""

    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]  # full l, w, h
    heading_rad: float = 0.0
    velocity_m_per_frame: tuple[float, float, float] = (0.0, 0.0, 0.0)
    track_id: int | None = None
    class_name: str = "Sedan"

    def pose(self, frame: int) -> np.ndarray:
        c = np.asarray(self.center_m, float) + frame * np.asarray(self.velocity_m_per_frame, float)
        return make_pose(rot_z(self.heading_rad), c)


@dataclass
class World:
    """Ground at ``ground_z_m`` (world z), boxes, and the LiDAR trajectory (LiDAR → world per frame)."""

    boxes: list[WorldBox]
    ego_poses: np.ndarray  # (F, 4, 4)
    ground_z_m: float = 0.0
    n_rings: int = 64
    n_columns: int = 1024
    vertical_fov_deg: tuple[float, float] = (-22.5, 22.5)
    max_range_m: float = 80.0
    noise_m: float = 0.0
    seed: int = 0
    extra: dict = field(default_factory=dict)
    # weather particles as the simulator draws them (synth/lidar.py): each ray returns from a particle with
    # this probability at min_range + Exp(mean) in front of its surface; rays drop out with dropout_probability
    particle_probability: float = 0.0
    particle_mean_range_m: float = 5.0
    dropout_probability: float = 0.0


def street_world(*, n_frames: int = 12, speed_m_per_frame: float = 0.8, n_columns: int = 1024,
                 lidar_height_m: float = 1.8, yaw_rate_rad_per_frame: float = 0.0, moving_car: bool = True,
                 noise_m: float = 0.0) -> World:
    """A street: building walls on both sides, pillars, a parked box and (optionally) a car driving ahead."""
    boxes = [WorldBox((30.0, 9.0, 4.0), (80.0, 1.0, 8.0)), WorldBox((30.0, -9.0, 4.0), (80.0, 1.0, 8.0)),
             WorldBox((30.0, 0.0, 4.0), (1.0, 1.0, 8.0), heading_rad=0.3)]
    # facades across the street ahead and behind, and recessed doorways: structure along the driving axis
    boxes += [WorldBox((75.0, 0.0, 4.0), (1.0, 20.0, 8.0)), WorldBox((-25.0, 0.0, 4.0), (1.0, 20.0, 8.0))]
    boxes += [WorldBox((x, s * 8.2, 1.5), (1.5, 0.8, 3.0)) for x in (12.0, 27.0, 41.0, 55.0) for s in (1, -1)]
    for i, x in enumerate(np.arange(6.0, 60.0, 7.0)):
        boxes.append(WorldBox((x, 6.5 if i % 2 else -6.5, 1.5), (0.6, 0.6, 3.0), heading_rad=0.4 * i))
    boxes.append(WorldBox((18.0, -4.0, 0.75), (4.0, 1.8, 1.5), heading_rad=0.05, track_id=2, class_name="Sedan"))
    if moving_car:
        boxes.append(WorldBox((10.0, 3.0, 0.8), (4.5, 1.9, 1.6), heading_rad=0.0,
                              velocity_m_per_frame=(1.2, 0.0, 0.0), track_id=1, class_name="Sedan"))
    poses = []
    for k in range(n_frames):
        yaw = k * yaw_rate_rad_per_frame
        poses.append(make_pose(rot_z(yaw), (k * speed_m_per_frame, 0.3 * np.sin(0.2 * k), lidar_height_m)))
    return World(boxes, np.stack(poses), n_columns=n_columns, noise_m=noise_m)


def lidar_rays(n_rings: int, n_columns: int, vertical_fov_deg=(-22.5, 22.5)) -> tuple[np.ndarray, np.ndarray]:
    """``(n_rings · n_columns, 3)`` unit ray directions (LiDAR frame) and their ring ids (0 = lowest)."""
    el = np.deg2rad(np.linspace(vertical_fov_deg[0], vertical_fov_deg[1], n_rings))
    az = np.linspace(np.pi, -np.pi, n_columns, endpoint=False)
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    return d, np.repeat(np.arange(n_rings), n_columns)


def _ray_box(origin: np.ndarray, dirs: np.ndarray, box: "WorldBox", frame: int) -> np.ndarray:
    """Entry distance of each ray into a box at ``frame`` (inf when missed): the simulator's slab test."""
    center = np.asarray(box.center_m, float) + frame * np.asarray(box.velocity_m_per_frame, float)
    t, _ = _box_hits(center, np.asarray(box.size_m, float), box.heading_rad, origin, dirs)
    return t


def raycast(world: World, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scan of ``frame``: ``(points (N, 3) LiDAR frame, ring (N,), hit_id (N,))``; ``hit_id`` is -1 for the
    ground, -3 for a weather particle, else the index of the box hit."""
    pose = world.ego_poses[frame]
    dirs_l, ring = lidar_rays(world.n_rings, world.n_columns, world.vertical_fov_deg)
    dirs_w = dirs_l @ np.ascontiguousarray(pose[:3, :3].T)
    origin = pose[:3, 3]
    best = np.full(dirs_w.shape[0], np.inf)
    hit_id = np.full(dirs_w.shape[0], -2, dtype=np.int64)
    with np.errstate(divide="ignore"):
        t_ground = np.where(dirs_w[:, 2] < -1e-9, (world.ground_z_m - origin[2]) / dirs_w[:, 2], np.inf)
    best = np.where(t_ground > 0, t_ground, np.inf)
    hit_id[np.isfinite(best)] = -1
    for b, box in enumerate(world.boxes):
        t = _ray_box(origin, dirs_w, box, frame)
        closer = t < best
        best[closer] = t[closer]
        hit_id[closer] = b
    keep = best <= world.max_range_m
    if world.particle_probability > 0 or world.dropout_probability > 0:
        weather = np.random.default_rng(10_000 + world.seed + frame)
        keep &= weather.random(best.shape[0]) >= world.dropout_probability
        r_particle = 0.5 + weather.exponential(world.particle_mean_range_m, best.shape[0])
        particle = (weather.random(best.shape[0]) < world.particle_probability) & \
            (r_particle < np.where(keep, best, np.inf))
        best = np.where(particle, r_particle, best)
        hit_id = np.where(particle, -3, hit_id)  # -3: a weather particle
        keep |= particle
    rng = best[keep]
    if world.noise_m > 0:
        rng = rng + np.random.default_rng(world.seed + frame).normal(0, world.noise_m, rng.shape)
    return dirs_l[keep] * rng[:, None], ring[keep], hit_id[keep]


def lidar_scan(world: World, frame: int, *, lidar_index: int, sequence: str = "") -> LidarScan:
    """A :class:`LidarScan` with K-Radar's 9 fields (intensity etc. synthetic)."""
    xyz, ring, _ = raycast(world, frame)
    n = xyz.shape[0]
    pts = np.zeros((n, len(LIDAR_FIELDS)), dtype=np.float32)
    pts[:, :3] = xyz
    pts[:, 3] = 100.0
    pts[:, LIDAR_FIELDS.index("ring")] = ring
    pts[:, LIDAR_FIELDS.index("range")] = np.linalg.norm(xyz, axis=1) * 1000.0
    return LidarScan(pts, sequence=sequence, lidar_index=lidar_index)


def labels_of(world: World, frame: int, *, sequence: str, radar_index: int, lidar_index: int) -> Labels:
    """Labels (boxes in the LiDAR frame) of the tracked boxes visible within the LiDAR's range."""
    to_lidar = invert(world.ego_poses[frame])
    boxes = []
    for box in world.boxes:
        if box.track_id is None:
            continue
        P = to_lidar @ box.pose(frame)
        if np.linalg.norm(P[:3, 3]) > world.max_range_m:
            continue
        boxes.append(Box3D(box.track_id, box.class_name, P[:3, 3], float(np.arctan2(P[1, 0], P[0, 0])),
                           np.asarray(box.size_m, float)))
    return Labels(sequence, radar_index, lidar_index, boxes)


def toy_grid() -> RadarGrid:
    """A small radar grid for tests: 4 × 48 × 8 × 24 (D, R, E, A), 0.5 m, ±14° elevation, ±46° azimuth."""
    return RadarGrid.uniform(n_range=48, range_step_m=0.5, n_elevation=8, elevation_step_deg=4.0, n_azimuth=24,
                             azimuth_step_deg=4.0, n_doppler=4, doppler_step_mps=0.5)


def write_world(world: World, root: str | Path, sequence: str = "1", *, grid: RadarGrid | None = None,
                calibration: Calibration | None = None, first_index: int = 1, write_radar: bool = True,
                radar_power=None) -> Path:
    """Write ``world`` as a K-Radar sequence (LiDAR, v2.0 labels, radar tensors, ``sim_truth/ego_poses.npz``).

    Radar tensors: unit noise everywhere, ``radar_power(frame, grid) -> (D, R, E, A)`` when given.
    Returns the sequence folder.
    """
    from denserradar.io.kradar import KRadarWriter

    grid = grid if grid is not None else toy_grid()
    calibration = calibration if calibration is not None else Calibration(frame_diff=0, dx=-1.0, dy=0.0,
                                                                           z_offset=0.5)
    writer = KRadarWriter(root, sequence, grid=grid, calibration=calibration, lidar_binary=True)
    lidar_idx = []
    for k in range(world.ego_poses.shape[0]):
        li = first_index + k
        ri = calibration.radar_index(li)
        writer.write_lidar(lidar_scan(world, k, lidar_index=li, sequence=sequence))
        writer.write_labels(labels_of(world, k, sequence=sequence, radar_index=ri, lidar_index=li))
        if write_radar:
            power = (radar_power(k, grid) if radar_power is not None
                     else np.random.default_rng(k).exponential(1.0, grid.shape).astype(np.float32))
            writer.write_radar(RadarFrame(np.asarray(power, np.float32), grid, sequence, ri))
        lidar_idx.append(li)
    from denserradar.io.sim_truth import write_ego_poses

    write_ego_poses(Path(root) / sequence, np.array(lidar_idx, dtype=np.int64), world.ego_poses)
    return Path(root) / sequence
