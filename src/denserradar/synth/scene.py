"""Procedural street scenes: a curving road, static street furniture and moving traffic.

The world frame is fixed per sequence (x, y horizontal, z up, metres). A scene is a set of analytic
primitives that the ray caster (:mod:`denserradar.synth.raycast`) intersects:

* the ground ``z = z0 + gx·x + gy·y + roughness(x, y)`` (gentle slope, small undulation);
* yaw-oriented boxes (walls, kerbs, guard rails, hedges, vehicle bodies);
* vertical finite cylinders (poles, tree trunks and crowns, pedestrians, riders).

Every primitive carries a material (index into :data:`MATERIALS`) and an object index (−1 for the
static world, else the index of a :class:`SceneObject` whose track id is stable over the sequence).
Moving objects drive or walk along the road with their own speeds; the ego vehicle follows the
right-hand lane at a speed varying smoothly in ``[ego_speed_min_mps, ego_speed_max_mps]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from denserradar.geometry.se3 import make_pose, rot_z
from denserradar.synth.config import SceneConfig

MATERIALS = ("asphalt", "concrete", "metal", "vegetation", "human", "vehicle")
ASPHALT, CONCRETE, METAL, VEGETATION, HUMAN, VEHICLE = range(len(MATERIALS))
FOLIAGE_MIN_RADIUS_M = 0.5  # vegetation cylinders wider than this are crowns (trunks are thinner)


# ---------------------------------------------------------------------------------------- road
@dataclass
class Road:
    """Centre line of a road with smoothly varying curvature, tabulated by arc length ``s`` (m)."""

    s: np.ndarray  # (S,) arc length samples (m)
    x: np.ndarray  # (S,)
    y: np.ndarray  # (S,)
    heading: np.ndarray  # (S,) tangent direction (rad)

    @classmethod
    def generate(cls, rng: np.random.Generator, *, curvature_max_per_m: float, curvature_period_m: float,
                 s_min: float = -200.0, s_max: float = 1200.0, step_m: float = 0.5) -> Road:
        s = np.arange(s_min, s_max + step_m, step_m)
        k0 = rng.uniform(-0.3, 0.3) * curvature_max_per_m
        k1 = rng.uniform(0.3, 0.7) * curvature_max_per_m
        phase = rng.uniform(0, 2 * np.pi)
        kappa = k0 + k1 * np.sin(2 * np.pi * s / curvature_period_m + phase)
        heading = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * step_m)])
        i0 = np.searchsorted(s, 0.0)
        heading -= heading[i0]
        x = np.concatenate([[0.0], np.cumsum(np.cos(0.5 * (heading[1:] + heading[:-1])) * step_m)])
        y = np.concatenate([[0.0], np.cumsum(np.sin(0.5 * (heading[1:] + heading[:-1])) * step_m)])
        return cls(s, x - x[i0], y - y[i0], heading)

    def pose2d(self, s, lateral):
        """Road coordinates (arc length ``s``, ``lateral`` offset to the left, m) → ``(x, y, heading)``."""
        s = np.asarray(s, dtype=np.float64)
        lateral = np.asarray(lateral, dtype=np.float64)
        x = np.interp(s, self.s, self.x)
        y = np.interp(s, self.s, self.y)
        h = np.interp(s, self.s, self.heading)
        return x - np.sin(h) * lateral, y + np.cos(h) * lateral, h


# -------------------------------------------------------------------------------------- ground
@dataclass
class Ground:
    """``z = z0 + gx·x + gy·y + roughness(x, y)`` (m); roughness is a sum of random sinusoids."""

    z0: float
    gx: float
    gy: float
    rough_k: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (W, 2) wave vectors (rad/m)
    rough_phase: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (W,)
    rough_amp: float = 0.0  # amplitude of each wave (m)

    @classmethod
    def generate(cls, rng: np.random.Generator, *, slope_max: float, roughness_m: float,
                 waves: int = 6) -> Ground:
        k = rng.uniform(0.3, 3.0, waves)[:, None] * _unit_angles(rng.uniform(0, 2 * np.pi, waves))
        amp = roughness_m * np.sqrt(2.0 / waves) if waves else 0.0
        return cls(0.0, float(rng.uniform(-slope_max, slope_max)), float(rng.uniform(-slope_max, slope_max)),
                   k, rng.uniform(0, 2 * np.pi, waves), float(amp))

    def plane_height(self, x, y):
        return self.z0 + self.gx * np.asarray(x) + self.gy * np.asarray(y)

    def roughness(self, x, y):
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if self.rough_amp == 0.0 or self.rough_k.size == 0:
            return np.zeros(np.broadcast(x, y).shape)
        arg = x[..., None] * self.rough_k[:, 0] + y[..., None] * self.rough_k[:, 1] + self.rough_phase
        return self.rough_amp * np.sin(arg).sum(-1)

    def roughness_and_gradient(self, x, y):
        """Roughness (m) and its gradient ``(dh/dx, dh/dy)`` at world ``(x, y)`` (one pass)."""
        x = np.asarray(x, dtype=np.float64)
        if self.rough_amp == 0.0 or self.rough_k.size == 0:
            z = np.zeros(x.shape)
            return z, z, z
        arg = x[..., None] * self.rough_k[:, 0] + np.asarray(y)[..., None] * self.rough_k[:, 1] + self.rough_phase
        c = np.cos(arg)
        return (self.rough_amp * np.sin(arg).sum(-1), self.rough_amp * (c @ self.rough_k[:, 0]),
                self.rough_amp * (c @ self.rough_k[:, 1]))

    def height(self, x, y):
        """Ground height (m) at world ``(x, y)``."""
        return self.plane_height(x, y) + self.roughness(x, y)

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the mean plane (up)."""
        n = np.array([-self.gx, -self.gy, 1.0])
        return n / np.linalg.norm(n)


def _unit_angles(angles: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(angles), np.sin(angles)], axis=-1)


# ------------------------------------------------------------------------------- primitives
@dataclass
class Primitives:
    """Analytic primitives of a scene at one instant, world frame.

    Boxes: ``box_center`` (B, 3), ``box_size`` (B, 3) full length (local x), width (y), height (z),
    ``box_yaw`` (B,) rad. Cylinders (vertical): ``cyl_base`` (C, 3) centre of the bottom disc,
    ``cyl_radius`` (C,), ``cyl_height`` (C,). ``*_material`` index :data:`MATERIALS`, ``*_object``
    the :class:`SceneObject` index (−1 static). ``*_velocity`` (·, 3) m/s of the primitive's centre
    and ``*_yaw_rate`` (·,) rad/s (rigid motion about the vertical through the centre).
    """

    box_center: np.ndarray
    box_size: np.ndarray
    box_yaw: np.ndarray
    box_material: np.ndarray
    box_object: np.ndarray
    cyl_base: np.ndarray
    cyl_radius: np.ndarray
    cyl_height: np.ndarray
    cyl_material: np.ndarray
    cyl_object: np.ndarray
    box_velocity: np.ndarray | None = None
    cyl_velocity: np.ndarray | None = None
    box_yaw_rate: np.ndarray | None = None
    cyl_yaw_rate: np.ndarray | None = None

    def __post_init__(self):
        if self.box_velocity is None:
            self.box_velocity = np.zeros((len(self.box_yaw), 3))
        if self.cyl_velocity is None:
            self.cyl_velocity = np.zeros((len(self.cyl_radius), 3))
        if self.box_yaw_rate is None:
            self.box_yaw_rate = np.zeros(len(self.box_yaw))
        if self.cyl_yaw_rate is None:
            self.cyl_yaw_rate = np.zeros(len(self.cyl_radius))

    @classmethod
    def empty(cls) -> Primitives:
        z3, z1 = np.zeros((0, 3)), np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(z3, z3, z1, zi, zi, z3, z1, z1, zi, zi)

    @classmethod
    def concat(cls, parts: list[Primitives]) -> Primitives:
        names = ["box_center", "box_size", "box_yaw", "box_material", "box_object", "cyl_base", "cyl_radius",
                 "cyl_height", "cyl_material", "cyl_object", "box_velocity", "cyl_velocity", "box_yaw_rate",
                 "cyl_yaw_rate"]
        return cls(*[np.concatenate([getattr(p, n) for p in parts], axis=0) for n in names])

    @property
    def num_boxes(self) -> int:
        return len(self.box_yaw)

    @property
    def num_cylinders(self) -> int:
        return len(self.cyl_radius)


# ------------------------------------------------------------------------------- moving objects
@dataclass
class Part:
    """A primitive of an object in the object frame (x forward, z up from the ground contact)."""

    kind: str  # "box" or "cyl"
    offset: tuple[float, float, float]  # box centre / cylinder base centre in the object frame (m)
    size: tuple[float, float, float]  # box (l, w, h) or cylinder (radius, height, 0)
    material: int


@dataclass
class SceneObject:
    """A labelled object moving along the road (``speed_mps`` may be 0: parked).

    Position at time ``t``: arc length ``s0 + direction·speed·t``, fixed ``lateral`` offset; heading
    follows the road (reversed for ``direction = −1``). ``size`` is the full label box (l, w, h).
    """

    track_id: int
    class_name: str
    size: tuple[float, float, float]
    parts: list[Part]
    s0: float
    lateral: float
    speed_mps: float
    direction: int = 1

    def pose2d(self, road: Road, t):
        s = self.s0 + self.direction * self.speed_mps * np.asarray(t, dtype=np.float64)
        x, y, h = road.pose2d(s, self.lateral)
        return x, y, h + (np.pi if self.direction < 0 else 0.0)


def _vehicle_parts(length: float, width: float, height: float, truck: bool) -> list[Part]:
    if truck:  # cab + cargo box: vehicle panels (radar: scattering centres + panel flash)
        cab = 0.22 * length
        return [Part("box", (length / 2 - cab / 2, 0, 0.4 + (0.85 * height - 0.4) / 2),
                     (cab, width, 0.85 * height - 0.4), VEHICLE),
                Part("box", (-cab / 2 - 0.1, 0, 0.5 + (height - 0.5) / 2), (length - cab - 0.2, width, height - 0.5),
                     VEHICLE)]
    body_top = 0.62 * height
    return [Part("box", (0, 0, 0.25 + (body_top - 0.25) / 2), (length, width, body_top - 0.25), VEHICLE),
            Part("box", (-0.08 * length, 0, body_top + (height - body_top) / 2), (0.55 * length, 0.92 * width,
                                                                                    height - body_top), VEHICLE)]


def _object_primitives(obj: SceneObject, index: int, road: Road, ground: Ground, t: float,
                       dt: float = 0.05) -> Primitives:
    x, y, h = obj.pose2d(road, t)
    x1, y1, h1 = obj.pose2d(road, t + dt)
    x0, y0, h0 = obj.pose2d(road, t - dt)
    z = float(ground.plane_height(x, y))
    z1, z0_ = float(ground.plane_height(x1, y1)), float(ground.plane_height(x0, y0))
    R = rot_z(float(h))
    boxes, cyls = [], []
    for part in obj.parts:
        c = np.array([x, y, z]) + R @ np.asarray(part.offset, dtype=np.float64)
        (boxes if part.kind == "box" else cyls).append((c, part))
    # Velocity of each part centre (rigid motion: translation + yaw about the object origin).
    v_origin = np.array([(x1 - x0), (y1 - y0), (z1 - z0_)]) / (2 * dt)
    yaw_rate = float(np.angle(np.exp(1j * (h1 - h0)))) / (2 * dt)

    def part_velocity(c):
        r = c - np.array([x, y, z])
        return v_origin + yaw_rate * np.array([-r[1], r[0], 0.0])

    B, C = len(boxes), len(cyls)
    return Primitives(
        np.array([b[0] for b in boxes]).reshape(B, 3), np.array([b[1].size for b in boxes], dtype=float).reshape(B, 3),
        np.full(B, float(h)), np.array([b[1].material for b in boxes], dtype=np.int64), np.full(B, index, np.int64),
        np.array([c[0] - [0, 0, 0] for c in cyls]).reshape(C, 3), np.array([c[1].size[0] for c in cyls], float),
        np.array([c[1].size[1] for c in cyls], float), np.array([c[1].material for c in cyls], dtype=np.int64),
        np.full(C, index, np.int64),
        np.array([part_velocity(b[0]) for b in boxes]).reshape(B, 3),
        np.array([part_velocity(c[0]) for c in cyls]).reshape(C, 3), np.full(B, yaw_rate), np.full(C, yaw_rate))


# ----------------------------------------------------------------------------- radar properties
def foliage_mask(prims: Primitives) -> tuple[np.ndarray, np.ndarray]:
    """``(B,)``, ``(C,)`` bool: the static vegetation primitives that are canopy (hedges, tree crowns).

    Canopy is partly transparent to 77 GHz radar (leaves and twigs, a loss per metre); trunks
    (vegetation cylinders up to :data:`FOLIAGE_MIN_RADIUS_M`) are solid like every other primitive.
    """
    boxes = (prims.box_material == VEGETATION) & (prims.box_object < 0)
    cyls = (prims.cyl_material == VEGETATION) & (prims.cyl_object < 0) & (prims.cyl_radius > FOLIAGE_MIN_RADIUS_M)
    return boxes, cyls


def object_frame(obj: SceneObject, road: Road, ground: Ground, t: float, dt: float = 0.05):
    """Pose and motion of ``obj`` at ``t``: ``(origin (3,), heading (rad), velocity (3,), yaw_rate (rad/s))``."""
    x, y, h = obj.pose2d(road, t)
    x1, y1, h1 = obj.pose2d(road, t + dt)
    x0, y0, h0 = obj.pose2d(road, t - dt)
    z = float(ground.plane_height(x, y))
    v = np.array([x1 - x0, y1 - y0, float(ground.plane_height(x1, y1)) - float(ground.plane_height(x0, y0))]) / (2 * dt)
    return np.array([float(x), float(y), z]), float(h), v, float(np.angle(np.exp(1j * (h1 - h0)))) / (2 * dt)


def centre_positions(size: tuple[float, float, float], centres) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Object-frame scattering centres of a box ``size`` (l, w, h) from ``ScatteringCentreConfig`` entries.

    Returns ``(position (N, 3) m, facing_deg (N,), rcs_dbsm (N,), lobe_width_deg (N,))`` with mirrored
    copies expanded.
    """
    L, W, H = size
    pos, face, rcs, width = [], [], [], []
    for c in centres:
        copies = [(1.0, 1.0)] + ([(-1.0, -1.0)] if c.mirror else [])
        for sy, sf in copies:
            pos.append((c.position[0] * L / 2, sy * c.position[1] * W / 2, c.position[2] * H))
            face.append(sf * c.facing_deg)
            rcs.append(c.rcs_dbsm)
            width.append(c.lobe_width_deg)
    return (np.array(pos, float).reshape(-1, 3), np.array(face, float), np.array(rcs, float), np.array(width, float))


def centre_rcs(aspect_deg: np.ndarray, facing_deg: np.ndarray, rcs_dbsm: np.ndarray,
               lobe_width_deg: np.ndarray) -> np.ndarray:
    """RCS (m²) of scattering centres seen from ``aspect_deg`` (object frame direction towards the radar).

    ``10^(rcs/10) · exp(−(Δ/width)²)`` for ``|Δ| < 90°``, 0 behind; isotropic where ``width ≥ 180``.
    """
    delta = np.abs(np.angle(np.exp(1j * np.deg2rad(np.asarray(aspect_deg) - facing_deg)), deg=True))
    lobe = np.exp(-(delta / lobe_width_deg) ** 2)
    iso = lobe_width_deg >= 180.0
    lobe = np.where(iso, 1.0, np.where(delta < 90.0, lobe, 0.0))
    return 10 ** (rcs_dbsm / 10) * lobe


# ----------------------------------------------------------------------------------------- scene
@dataclass
class Scene:
    """A whole sequence's world: road, ground, static primitives, moving objects and the ego path."""

    road: Road
    ground: Ground
    static: Primitives
    objects: list[SceneObject]
    ego_s_table: np.ndarray  # (T,) ego arc length at ``ego_t_table``
    ego_t_table: np.ndarray  # (T,) s
    ego_lateral: float
    lidar_height_m: float

    # ---- ego
    def ego_s(self, t):
        return np.interp(t, self.ego_t_table, self.ego_s_table)

    def lidar_pose(self, t: float) -> np.ndarray:
        """4 × 4 LiDAR frame → world at time ``t`` (s): x along the road, z along the ground normal."""
        x, y, h = self.road.pose2d(self.ego_s(t), self.ego_lateral)
        z = float(self.ground.plane_height(x, y))
        n = self.ground.normal
        fwd = np.array([np.cos(h), np.sin(h), 0.0])
        fwd -= n * (fwd @ n)
        fwd /= np.linalg.norm(fwd)
        left = np.cross(n, fwd)
        R = np.stack([fwd, left, n], axis=1)
        return make_pose(R, np.array([x, y, z]) + n * self.lidar_height_m)

    def ego_velocity(self, t: float, point_in_lidar: np.ndarray, dt: float = 0.02) -> np.ndarray:
        """World velocity (m/s) of a point fixed to the ego vehicle (given in the LiDAR frame)."""
        p = np.append(np.asarray(point_in_lidar, dtype=np.float64), 1.0)
        return ((self.lidar_pose(t + dt) @ p)[:3] - (self.lidar_pose(t - dt) @ p)[:3]) / (2 * dt)

    # ---- primitives at an instant
    def primitives_at(self, t: float) -> Primitives:
        parts = [self.static] + [_object_primitives(o, i, self.road, self.ground, t)
                                 for i, o in enumerate(self.objects)]
        return Primitives.concat(parts)


def generate_scene(rng: np.random.Generator, cfg: SceneConfig, *, duration_s: float) -> Scene:
    """Draw a street scene for a sequence of ``duration_s`` seconds (see module docstring)."""
    road = Road.generate(rng, curvature_max_per_m=cfg.curvature_max_per_m, curvature_period_m=cfg.curvature_period_m)
    ground = Ground.generate(rng, slope_max=cfg.ground_slope_max, roughness_m=cfg.ground_roughness_m)
    lane = cfg.lane_width_m
    half_road = cfg.lanes_per_direction * lane
    ego_lateral = -lane / 2  # right-hand lane nearest the centre line

    # Ego speed: a smooth random profile in [min, max], integrated to arc length.
    t_table = np.arange(-1.0, duration_s + 2.0, 0.01)
    vmin, vmax = cfg.ego_speed_min_mps, max(cfg.ego_speed_max_mps, cfg.ego_speed_min_mps)
    mean = rng.uniform(vmin, vmax)
    amp = min(mean - vmin, vmax - mean) * rng.uniform(0.3, 1.0)
    speed = np.clip(mean + amp * np.sin(2 * np.pi * t_table / rng.uniform(8, 30) + rng.uniform(0, 2 * np.pi)),
                    vmin, vmax)
    s_table = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t_table))])
    s_table -= np.interp(0.0, t_table, s_table)
    s_lo, s_hi = -60.0, float(s_table[-1]) + 160.0

    boxes: list[tuple] = []  # (center, size, yaw, material)
    cyls: list[tuple] = []  # (base, radius, height, material)

    def add_box_along(s_a: float, s_b: float, lateral: float, width: float, height: float, z_bottom: float,
                      material: int):
        """A box between arc lengths s_a..s_b at ``lateral`` (centre line of the box)."""
        s_mid = 0.5 * (s_a + s_b)
        x, y, h = road.pose2d(s_mid, lateral)
        z = float(ground.plane_height(x, y)) + z_bottom + height / 2
        boxes.append((np.array([x, y, z]), np.array([s_b - s_a, width, height]), float(h), material))

    def add_cyl(s: float, lateral: float, radius: float, height: float, z_bottom: float, material: int):
        x, y, _ = road.pose2d(s, lateral)
        cyls.append((np.array([x, y, float(ground.plane_height(x, y)) + z_bottom]), radius, height, material))

    for side in (-1, 1):
        kerb = side * (half_road + 0.15)
        building_line = side * (half_road + cfg.sidewalk_width_m + 0.3)
        # kerbs: 5 m concrete segments, 0.15 m high
        for s in np.arange(s_lo, s_hi, 5.0):
            add_box_along(s, s + 4.95, kerb, 0.3, 0.15, 0.0, CONCRETE)
        # side streets: gaps of the block row with a building row across their far end (seen through the gap)
        crossings = []
        if cfg.side_street_spacing_m > 0:
            s = s_lo + rng.uniform(0, cfg.side_street_spacing_m)
            while s < s_hi:
                width = rng.uniform(cfg.side_street_width_m * 0.8, cfg.side_street_width_m * 1.2)
                crossings.append((s, s + width))
                far = building_line + side * rng.uniform(18.0, 40.0)
                add_box_along(s - 4.0, s + width + 4.0, far + side * 5.0, 10.0, rng.uniform(5, 15), 0.0, CONCRETE)
                s += width + rng.uniform(0.6, 1.4) * cfg.side_street_spacing_m

        def in_crossing(a: float, b: float, crossings=crossings) -> float | None:
            """End of the side street that [a, b) runs into, else None."""
            for c0, c1 in crossings:
                if a < c1 and b > c0:
                    return c1
            return None

        # building blocks (deep boxes: fronts at varying setbacks, so their side walls face along the road);
        # trees and hedges where there is no building
        s = s_lo
        while s < s_hi:
            length = rng.uniform(8, 30)
            end = in_crossing(s, s + length)
            if end is not None:  # the block row stops at the side street
                c0 = max(c for c, _ in crossings if c < end)
                if c0 - s > 4.0:
                    length = c0 - s
                else:
                    s = end
                    continue
            if rng.random() < cfg.building_probability:
                height = rng.uniform(4, 16)
                setback = rng.uniform(0, cfg.building_setback_max_m)
                depth = rng.uniform(cfg.building_depth_min_m, cfg.building_depth_max_m)
                add_box_along(s, s + length, building_line + side * (setback + depth / 2), depth, height, 0.0,
                              CONCRETE)
            else:
                for st in np.arange(s + rng.uniform(0, cfg.tree_spacing_m), s + length, cfg.tree_spacing_m):
                    lat = side * (half_road + rng.uniform(1.5, cfg.sidewalk_width_m + 2.0))
                    trunk_h = rng.uniform(1.8, 3.0)
                    add_cyl(st, lat, rng.uniform(0.12, 0.3), trunk_h, 0.0, VEGETATION)
                    add_cyl(st, lat, rng.uniform(1.2, 2.8), rng.uniform(2.0, 5.0), trunk_h, VEGETATION)
                if rng.random() < 0.5:
                    add_box_along(s, s + length, building_line + side * 0.5, 0.8, rng.uniform(0.6, 1.4), 0.0,
                                  VEGETATION)
            s += length + rng.uniform(0, 6)
        # traffic signs: a metal panel on a post, facing the traffic (its normal along the road)
        if cfg.sign_spacing_m > 0:
            for s in np.arange(s_lo + rng.uniform(0, cfg.sign_spacing_m), s_hi, cfg.sign_spacing_m):
                s_p = s + rng.uniform(-5, 5)
                lat = side * (half_road + rng.uniform(0.5, 1.2))
                add_cyl(s_p, lat, 0.04, 2.0, 0.0, METAL)
                size = rng.uniform(0.6, 0.9)
                add_box_along(s_p - 0.03, s_p + 0.03, lat, size, size, 2.0, METAL)
        # street cabinets / bus-stop walls on the sidewalk: small boxes of every orientation
        if cfg.cabinet_spacing_m > 0:
            for s in np.arange(s_lo + rng.uniform(0, cfg.cabinet_spacing_m), s_hi, cfg.cabinet_spacing_m):
                s_c = s + rng.uniform(-5, 5)
                lat = side * (half_road + rng.uniform(1.0, max(1.2, cfg.sidewalk_width_m - 0.8)))
                along, across = rng.uniform(0.5, 2.5), rng.uniform(0.4, 1.2)
                if rng.random() < 0.5:
                    along, across = across, along
                add_box_along(s_c - along / 2, s_c + along / 2, lat, across, rng.uniform(1.0, 2.2), 0.0,
                              CONCRETE if rng.random() < 0.5 else METAL)
        # guard rails: 20 m stretches just inside the kerb line
        for s in np.arange(s_lo, s_hi, 20.0):
            if rng.random() < cfg.guard_rail_probability:
                add_box_along(s, s + 19.8, side * (half_road + 0.6), 0.06, 0.32, 0.45, METAL)
                for sp in np.arange(s + 1.0, s + 20.0, 4.0):  # posts
                    add_cyl(sp, side * (half_road + 0.66), 0.05, 0.75, 0.0, METAL)
        # street-light poles
        for s in np.arange(s_lo + rng.uniform(0, cfg.pole_spacing_m), s_hi, cfg.pole_spacing_m):
            s_p = s + rng.uniform(-3, 3)
            add_cyl(s_p, side * (half_road + 0.8), rng.uniform(0.08, 0.15), rng.uniform(6, 9), 0.0, METAL)
    # median guard rail on part of the road
    for s in np.arange(s_lo, s_hi, 20.0):
        if rng.random() < 0.5 * cfg.guard_rail_probability:
            add_box_along(s, s + 19.8, 0.0, 0.06, 0.32, 0.45, METAL)

    static = Primitives(
        np.array([b[0] for b in boxes]).reshape(-1, 3), np.array([b[1] for b in boxes]).reshape(-1, 3),
        np.array([b[2] for b in boxes], float), np.array([b[3] for b in boxes], np.int64),
        np.full(len(boxes), -1, np.int64),
        np.array([c[0] for c in cyls]).reshape(-1, 3), np.array([c[1] for c in cyls], float),
        np.array([c[2] for c in cyls], float), np.array([c[3] for c in cyls], np.int64),
        np.full(len(cyls), -1, np.int64))

    objects: list[SceneObject] = []

    def new_object(class_name, size, parts, s0, lateral, speed, direction):
        objects.append(SceneObject(len(objects) + 1, class_name, size, parts, s0, lateral, speed, direction))

    ego_end = float(s_table[-1])
    # parked cars along the right kerb
    for s in np.arange(s_lo, s_hi, 7.0):
        if rng.random() < cfg.parked_car_probability:
            L, W, H = rng.uniform(4.2, 4.9), rng.uniform(1.75, 1.95), rng.uniform(1.4, 1.6)
            new_object("Sedan", (L, W, H), _vehicle_parts(L, W, H, False), s + 3.5, -(half_road - 1.1), 0.0, 1)
    # moving vehicles in all lanes (the ego's lane too, ahead of it)
    for _ in range(cfg.moving_vehicles):
        truck = rng.random() < cfg.truck_fraction
        L, W, H = ((rng.uniform(7, 11), rng.uniform(2.3, 2.5), rng.uniform(2.8, 3.6)) if truck else
                   (rng.uniform(4.2, 4.9), rng.uniform(1.75, 1.95), rng.uniform(1.4, 1.6)))
        direction = 1 if rng.random() < 0.5 else -1
        # the outer right lane is for parking; traffic in the ego's lane keeps its distance
        lanes = cfg.lanes_per_direction - 1 if direction > 0 and cfg.lanes_per_direction > 1 else \
            cfg.lanes_per_direction
        lane_index = int(rng.integers(0, lanes))
        lateral = -direction * (lane / 2 + lane_index * lane)
        if direction > 0 and lateral == ego_lateral:  # leading vehicle at the ego's mean speed
            speed = max(mean * rng.uniform(0.95, 1.05), 0.0)
            s0 = rng.uniform(40, 90)
        else:
            speed = rng.uniform(3, 14)
            # place it so that it is near the ego for part of the sequence
            s_meet = rng.uniform(0, ego_end + 60)
            t_meet = rng.uniform(0, duration_s)
            s0 = s_meet - direction * speed * t_meet
        new_object("Bus or Truck" if truck else "Sedan", (L, W, H), _vehicle_parts(L, W, H, truck), s0, lateral,
                   speed, direction)
    # pedestrians on the sidewalks
    for _ in range(cfg.pedestrians):
        side = 1 if rng.random() < 0.5 else -1
        height = rng.uniform(1.55, 1.9)
        new_object("Pedestrian", (0.6, 0.6, height), [Part("cyl", (0, 0, 0), (0.25, height, 0), HUMAN)],
                   rng.uniform(s_lo + 30, s_hi - 30), side * (half_road + rng.uniform(0.8, cfg.sidewalk_width_m)),
                   rng.uniform(0.0, 1.6), 1 if rng.random() < 0.5 else -1)
    # cyclists at the right road edge
    for _ in range(cfg.cyclists):
        parts = [Part("box", (0, 0, 0.5), (1.7, 0.12, 0.7), VEHICLE),
                 Part("cyl", (-0.1, 0, 0.85), (0.22, 0.9, 0), HUMAN)]
        new_object("Bicycle", (1.8, 0.6, 1.75), parts, rng.uniform(0, ego_end + 80), -(half_road - 0.7),
                   rng.uniform(3, 7), 1)

    return Scene(road, ground, static, objects, s_table, t_table, ego_lateral, cfg.lidar_height_m)
