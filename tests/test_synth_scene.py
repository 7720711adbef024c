"""Scenes, the analytic ray caster and the LiDAR model of the simulator."""

import numpy as np
import pytest

from denserradar.synth.config import SynthConfig
from denserradar.synth.lidar import lidar_directions, simulate_lidar
from denserradar.synth.raycast import cast_rays
from denserradar.synth.scene import ASPHALT, CONCRETE, METAL, Ground, Primitives, Road, generate_scene


def prims(boxes=(), cyls=()):
    """Primitives from ``(center, size, yaw, material)`` boxes and ``(base, radius, height, material)`` cylinders."""
    B, C = len(boxes), len(cyls)
    return Primitives(np.array([b[0] for b in boxes], float).reshape(B, 3),
                      np.array([b[1] for b in boxes], float).reshape(B, 3), np.array([b[2] for b in boxes], float),
                      np.array([b[3] for b in boxes], np.int64), np.full(B, -1, np.int64),
                      np.array([c[0] for c in cyls], float).reshape(C, 3), np.array([c[1] for c in cyls], float),
                      np.array([c[2] for c in cyls], float), np.array([c[3] for c in cyls], np.int64),
                      np.full(C, -1, np.int64))


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# ---------------------------------------------------------------------------------- hand cases
def test_flat_ground_hit_distance():
    ground = Ground(0.0, 0.0, 0.0)
    d = unit([[1.0, 0.0, -1.0], [0.0, 1.0, -0.5], [1.0, 0.0, 0.1]])
    hits = cast_rays(np.array([0, 0, 2.0]), d, ground=ground, prims=Primitives.empty())
    np.testing.assert_allclose(hits.t[:2], [2 * np.sqrt(2), 2 * np.sqrt(5)])  # (2, 0, -2), (0, 4, -2)
    assert not np.isfinite(hits.t[2])  # looking up: no hit
    np.testing.assert_allclose(hits.normal[0], [0, 0, 1])
    assert hits.material[0] == ASPHALT and hits.material[2] == -1


def test_sloped_ground_hit():
    ground = Ground(0.5, 0.1, 0.0)  # z = 0.5 + 0.1 x
    hits = cast_rays(np.array([0, 0, 2.0]), unit([[1.0, 0.0, -0.5]]), ground=ground, prims=Primitives.empty())
    # 2 - 0.5 s = 0.5 + 0.1 s  →  s = 2.5 along x, point (2.5, 0, 0.75)
    p = hits.points(np.array([0, 0, 2.0]), unit([[1.0, 0.0, -0.5]]))[0]
    np.testing.assert_allclose(p, [2.5, 0, 0.75], atol=1e-12)


def test_box_hit_face_and_normal():
    # a 2 m cube centred 10 m ahead, rotated 90° (same shape): the front face is at x = 9
    box = prims(boxes=[([10.0, 0, 0], [2.0, 2.0, 2.0], np.pi / 2, METAL)])
    d = unit([[1.0, 0, 0], [1.0, 0.05, 0.05], [1.0, 0.5, 0]])
    hits = cast_rays(np.zeros(3), d, ground=None, prims=box)
    assert hits.t[0] == pytest.approx(9.0)
    np.testing.assert_allclose(hits.normal[0], [-1, 0, 0], atol=1e-12)
    assert hits.t[1] == pytest.approx(9.0 / d[1, 0])
    assert not np.isfinite(hits.t[2])  # y at x=9 is 4.5: misses
    assert hits.material[0] == METAL and hits.prim[0] == 0


def test_cylinder_side_and_cap():
    cyl = prims(cyls=[([5.0, 0, 0], 0.5, 2.0, METAL)])
    d = unit([[1.0, 0, 0.1], [0.0, 0, 1.0]])
    hits = cast_rays(np.array([0, 0, 0.5]), d, ground=None, prims=cyl)
    assert hits.t[0] * d[0, 0] == pytest.approx(4.5)
    np.testing.assert_allclose(hits.normal[0][:2], [-1, 0], atol=1e-9)
    assert not np.isfinite(hits.t[1])
    # from above: the top cap at z = 2
    top = cast_rays(np.array([5.2, 0, 4.0]), unit([[0, 0, -1.0]]), ground=None, prims=cyl)
    assert top.t[0] == pytest.approx(2.0)
    np.testing.assert_allclose(top.normal[0], [0, 0, 1])


def test_nearest_surface_wins_occlusion():
    wall = ([10.0, 0, 1.0], [0.3, 8.0, 4.0], 0.0, CONCRETE)
    car = ([15.0, 0, 0.75], [4.5, 1.8, 1.5], 0.0, METAL)
    hits = cast_rays(np.array([0, 0, 1.0]), unit([[1.0, 0, 0], [1.0, 0.0, -0.02]]), ground=Ground(0, 0, 0),
                     prims=prims(boxes=[car, wall]))
    assert np.all(hits.material == CONCRETE)
    assert hits.t[0] == pytest.approx(9.85)


def test_ties_go_to_the_lower_primitive_and_boxes_across_the_azimuth_seam_are_hit():
    # two identical boxes: the first one in the list wins, whichever material it has
    a = ([10.0, 0, 0], [2.0, 2.0, 2.0], 0.0, METAL)
    b = ([10.0, 0, 0], [2.0, 2.0, 2.0], 0.0, CONCRETE)
    d = unit([[1.0, 0, 0], [1.0, 0.02, 0.01]])
    for first, second in ((a, b), (b, a)):
        hits = cast_rays(np.zeros(3), d, ground=None, prims=prims(boxes=[first, second]))
        assert np.all(hits.prim == 0) and np.all(hits.material == first[3])
    # a box straight behind the sensor spans azimuth ±180°: rays on both sides of the seam hit it
    behind = prims(boxes=[([-10.0, 0, 0], [2.0, 4.0, 2.0], 0.0, METAL)])
    az = np.deg2rad([179.0, -179.0, 180.0, 160.0])
    d = np.stack([np.cos(az), np.sin(az), np.zeros(4)], 1)
    hits = cast_rays(np.zeros(3), d, ground=None, prims=behind)
    np.testing.assert_allclose(hits.t[:3], 9.0 / np.abs(np.cos(az[:3])))
    assert not np.isfinite(hits.t[3])  # |y| ≥ 3.3 at x = −9 … −11: beside the 4 m wide box


# ---------------------------------------------------------------------------------- naive reference
def naive_box_t(o, d, center, size, yaw):
    """Ray-box entry distance: intersect the six face planes one by one, keep points on the face."""
    c, s = np.cos(yaw), np.sin(yaw)
    axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # box axes in the world
    best = np.inf
    for k in range(3):
        for sign in (-1.0, 1.0):
            n = sign * axes[k]
            q = center + n * size[k] / 2
            denom = d @ n
            if abs(denom) < 1e-12:
                continue
            t = ((q - o) @ n) / denom
            if t <= 1e-6:
                continue
            p_local = axes @ (o + t * d - center)
            if np.all(np.abs(p_local) <= size / 2 + 1e-9):
                best = min(best, t)
    return best


def test_box_casting_matches_naive_face_planes():
    rng = np.random.default_rng(0)
    boxes = [(rng.uniform([-20, -20, 0], [20, 20, 2]), rng.uniform(0.5, 5, 3), rng.uniform(-np.pi, np.pi), METAL)
             for _ in range(12)]
    boxes = [b for b in boxes if np.linalg.norm(b[0][:2]) > 4]
    o = np.array([0.0, 0.0, 1.0])
    d = unit(rng.normal(size=(400, 3)) * [1, 1, 0.2])
    hits = cast_rays(o, d, ground=None, prims=prims(boxes=boxes))
    for i in range(len(d)):
        ref = min(naive_box_t(o, d[i], b[0], b[1], b[2]) for b in boxes)
        if np.isfinite(ref):
            assert hits.t[i] == pytest.approx(ref, abs=1e-9)
        else:
            assert not np.isfinite(hits.t[i])


def test_culling_does_not_lose_hits_compared_with_brute_force():
    """The azimuth/elevation culling must give what testing every ray against every primitive gives."""
    from denserradar.synth import raycast

    scene = generate_scene(np.random.default_rng(4), SynthConfig().scene, duration_s=2.0)
    p = scene.primitives_at(1.0)
    T = scene.lidar_pose(1.0)
    dirs, _ = lidar_directions(16, 256, 22.5)
    dirs = dirs @ T[:3, :3].T
    hits = cast_rays(T[:3, 3], dirs, ground=scene.ground, prims=p)
    best = np.full(len(dirs), np.inf)
    for b in range(p.num_boxes):
        t, _ = raycast._box_hits(p.box_center[b], p.box_size[b], p.box_yaw[b], T[:3, 3], dirs)
        best = np.minimum(best, t)
    for c in range(p.num_cylinders):
        t, _ = raycast._cylinder_hits(p.cyl_base[c], p.cyl_radius[c], p.cyl_height[c], T[:3, 3], dirs)
        best = np.minimum(best, t)
    tg, _ = raycast._intersect_ground(scene.ground, T[:3, 3], dirs, np.inf)
    best = np.minimum(best, tg)
    np.testing.assert_allclose(hits.t, best)


# ---------------------------------------------------------------------------------- scene and LiDAR
def test_road_geometry_and_scene_determinism():
    road = Road.generate(np.random.default_rng(1), curvature_max_per_m=0.0, curvature_period_m=100.0)
    x, y, h = road.pose2d(np.array([10.0]), np.array([2.0]))
    np.testing.assert_allclose([x[0], y[0], h[0]], [10.0, 2.0, 0.0], atol=1e-9)  # straight road
    a = generate_scene(np.random.default_rng(9), SynthConfig().scene, duration_s=3.0)
    b = generate_scene(np.random.default_rng(9), SynthConfig().scene, duration_s=3.0)
    np.testing.assert_array_equal(a.static.box_center, b.static.box_center)
    assert [o.track_id for o in a.objects] == list(range(1, len(a.objects) + 1))
    # the ego moves at 0..15 m/s and stays level with the ground (LiDAR 1.9 m above it)
    speeds = np.diff(a.ego_s(np.arange(0, 3.0, 0.1))) / 0.1
    assert np.all(speeds >= -1e-9) and np.all(speeds <= 15.0 + 1e-6)
    T = a.lidar_pose(1.0)
    assert T[2, 3] - a.ground.plane_height(T[0, 3], T[1, 3]) == pytest.approx(1.9, abs=0.01)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_moving_object_velocity_matches_its_motion():
    scene = generate_scene(np.random.default_rng(5), SynthConfig().scene, duration_s=3.0)
    idx = next(i for i, o in enumerate(scene.objects) if o.speed_mps > 2)
    p0, p1 = scene.primitives_at(1.0), scene.primitives_at(1.1)
    sel = np.flatnonzero(p0.box_object == idx)[:1]
    if sel.size == 0:
        sel = np.flatnonzero(p0.cyl_object == idx)[:1]
        v = (p1.cyl_base[sel] - p0.cyl_base[sel]) / 0.1
        np.testing.assert_allclose(p0.cyl_velocity[sel], v, rtol=0.05, atol=0.05)
    else:
        v = (p1.box_center[sel] - p0.box_center[sel]) / 0.1
        np.testing.assert_allclose(p0.box_velocity[sel], v, rtol=0.05, atol=0.05)


def test_lidar_scan_fields_noise_and_weather():
    cfg = SynthConfig()
    ground = Ground(0.0, 0.0, 0.0)
    pose = np.eye(4)
    pose[2, 3] = 1.9
    wall = prims(boxes=[([12.0, 0, 2.0], [0.4, 30.0, 4.0], 0.0, CONCRETE)])
    pts = simulate_lidar(pose, ground=ground, prims=wall, cfg=cfg.lidar, columns=256, materials=cfg.materials,
                         weather=cfg.weather_for("normal"), rng=np.random.default_rng(0))
    assert pts.shape == (64 * 256, 9) and pts.dtype == np.float32
    ring = pts[:, 6]
    assert ring.min() == 0 and ring.max() == 63
    front = (np.abs(pts[:, 1]) < 3) & (pts[:, 0] > 5) & (pts[:, 2] > -1.5)
    # wall face at x = 11.8 in the LiDAR frame, range noise 2 cm
    assert np.abs(pts[front, 0] - 11.8).max() < 0.12
    assert np.std(pts[front, 0] - 11.8) == pytest.approx(0.02 * np.mean(1 / np.cos(np.arctan2(
        np.hypot(pts[front, 1], pts[front, 2]), pts[front, 0]))) * 1.0, rel=0.35)
    r = np.linalg.norm(pts[:, :3], axis=1)
    valid = r > 0
    np.testing.assert_allclose(pts[valid, 8] / 1000.0, r[valid], atol=2e-3)  # range field in mm
    # ground points lie on z = -1.9 in the LiDAR frame
    gnd = valid & (pts[:, 2] < -1.5)
    assert np.abs(pts[gnd, 2] + 1.9).mean() < 0.05
    # fog: far returns vanish, particle returns appear near the sensor
    fog = simulate_lidar(pose, ground=ground, prims=wall, cfg=cfg.lidar, columns=256, materials=cfg.materials,
                         weather=cfg.weather_for("heavysnow"), rng=np.random.default_rng(0))
    fr = np.linalg.norm(fog[:, :3], axis=1)
    assert (fr > 0).sum() < valid.sum()
    assert ((fr > 0) & (fr < 4.0) & (np.abs(fog[:, 2]) < 1.5)).sum() > ((r > 0) & (r < 4.0) & (np.abs(pts[:, 2]) < 1.5)).sum()
