"""A simulated K-Radar sequence: one frame at a time (:meth:`SequenceSimulator.simulate_frame`), or a
whole dataset written in K-Radar's layout (:func:`synthesize_dataset`).

Radar-visible truth: the radar's scene-sampling rays (jittered, ``rays_per_bin`` per grid bin and
axis, first solid hit = occlusion; canopy is partly transparent) give both the surface scatterers and
``sim_truth/surface_RRRRR.npy`` (their hit points inside the grid's range and field of view: ground
included, surfaces behind canopy with ≤ 10 dB two-way loss included, ghosts and clutter excluded).
Objects add their scattering centres and, under cars and trucks, the chassis via the ground bounce.
Labels: objects near the radar's field of view with at least 3 LiDAR points in their box.

Randomness: every draw comes from ``np.random.default_rng([seed, sequence_index, stream])``
(stream 0 = the scene, ``1 + i`` = frame ``i``), so a frame is the same whatever order, process or
rerun produced it.

Example (notebook)::

    from denserradar.synth import SequenceSimulator, SynthConfig
    sim = SequenceSimulator(SynthConfig(preset="mini"), sequence_index=0)
    frame = sim.simulate_frame(3)          # SimFrame: radar, lidar, labels, surface, pose
    frame.radar.power.shape                # (16, 128, 16, 48)
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from denserradar.geometry.grid import RadarGrid, cartesian_to_polar, polar_to_cartesian
from denserradar.geometry.se3 import DEFAULT_Z_OFFSET_M, Calibration, invert, yaw_of
from denserradar.io import sim_truth
from denserradar.io.atomic import is_disk_error
from denserradar.io.batch import FrameResult, map_frames
from denserradar.io.types import Box3D, Labels, LidarScan, RadarFrame
from denserradar.synth.config import SynthConfig, sequence_weather, world_hash_fields
from denserradar.synth.foliage import canopy_path_length, select_primitives
from denserradar.synth.lidar import simulate_lidar
from denserradar.synth.radar import (
    ArrayResponse,
    Scatterers,
    VolumeReturn,
    backscatter_coefficient,
    channel_error_matrix,
    complex_permittivity,
    draw_element_errors,
    footprint_spread,
    fresnel_te,
    highpass_gain,
    noise_floor,
    radar_constant,
    render_power,
)
from denserradar.synth.raycast import cast_rays
from denserradar.synth.scene import (
    ASPHALT,
    CONCRETE,
    MATERIALS,
    Scene,
    centre_positions,
    centre_rcs,
    foliage_mask,
    generate_scene,
    object_frame,
)
from denserradar.synth.weather import (
    beam_solid_angle,
    doppler_share,
    path_loss_db,
    volume_power_per_bin,
    volume_reflectivity,
)

(KIND_SURFACE, KIND_GROUND_GHOST, KIND_WALL_GHOST, KIND_DOUBLE_BOUNCE, KIND_CLUTTER, KIND_LEAKAGE, KIND_CENTRE,
 KIND_UNDERBODY, KIND_WHEEL) = range(9)  # KIND_WHEEL: rim points of a rolling wheel (micro_doppler_wheels)


@dataclass
class SimFrame:
    """Everything simulated for one frame (LiDAR frame = label frame; radar frame = tensor frame).

    Attributes:
        radar: the 4D tensor ``(D, R, E, A)`` float32.
        lidar: the scan ``(N, 9)`` in the LiDAR frame.
        labels: boxes in the LiDAR frame with stable track ids.
        surface: ``(M, 3)`` float32 true radar-visible surface samples, radar frame, inside the grid.
        lidar_particles: ``(P,)`` int64 rows of ``lidar`` that are weather-particle returns (truth).
        velocity: the exact motion of the frame (radar, surface samples row by row, objects), radar frame.
        pose: 4 × 4 LiDAR frame → world.
        scatterers: the scatterers that made the tensor (diagnostics).
        timings: seconds per stage.
    """

    sequence: str
    lidar_index: int
    radar_index: int
    time_s: float
    radar: RadarFrame
    lidar: LidarScan
    labels: Labels
    surface: np.ndarray
    pose: np.ndarray
    scatterers: Scatterers
    timings: dict = field(default_factory=dict)
    lidar_particles: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    velocity: sim_truth.VelocityTruth | None = None


class SequenceSimulator:
    """The world of one sequence (scene, calibration, weather) and its frames.

    Args:
        cfg: simulator configuration (preset, physics).
        sequence_index: 0-based index; the sequence folder is ``str(sequence_index + 1)``.
        weather: condition for this sequence (default: ``cfg.weather``; ``"mixed"`` draws one, ``"cycle"`` takes the
            ``sequence_index``-th of :data:`WEATHER_CONDITIONS`, :func:`~denserradar.synth.config.sequence_weather`).
        scene: a hand-made world instead of a generated one (tests, notebooks).
        calibration: instead of the drawn one.
    """

    def __init__(self, cfg: SynthConfig, *, sequence_index: int = 0, weather: str | None = None,
                 scene: Scene | None = None, calibration: Calibration | None = None):
        if sequence_index < 0:
            raise ValueError(f"sequence_index must be >= 0, got {sequence_index}")
        self.cfg = cfg
        self.sequence_index = sequence_index
        self.sequence = str(sequence_index + 1)
        rng = np.random.default_rng([cfg.seed, sequence_index, 0])
        weather = weather or cfg.weather
        weather = sequence_weather(weather, sequence_index, rng)
        self.weather_name = weather
        self.weather = cfg.weather_for(weather)
        self.grid = RadarGrid.preset(cfg.preset)
        self.columns = cfg.lidar.columns_mini if cfg.preset == "mini" else cfg.lidar.columns_kradar
        self.num_frames = cfg.frames
        duration = cfg.frames / cfg.scene.frame_rate_hz
        generated = generate_scene(rng, cfg.scene, duration_s=duration)
        self.scene: Scene = scene if scene is not None else generated
        # Calibration like K-Radar's: radar ~2.5 m ahead of and 0.7 m below the LiDAR, a small dy.
        self.calibration = Calibration(frame_diff=int(rng.choice([-1, 2, 3, 5, 6])),
                                       dx=round(float(-2.5 + rng.uniform(-0.15, 0.15)), 3),
                                       dy=round(float(rng.uniform(0.1, 0.4)), 3), z_offset=DEFAULT_Z_OFFSET_M)
        if calibration is not None:
            self.calibration = calibration
        self.first_lidar_index = 1 + max(0, -self.calibration.frame_diff)
        rc = cfg.radar
        self.response = ArrayResponse.build(
            self.grid, azimuth_elements=rc.azimuth_elements, elevation_elements=rc.elevation_elements,
            azimuth_sidelobe_db=rc.azimuth_sidelobe_db, elevation_sidelobe_db=rc.elevation_sidelobe_db,
            element_pattern_exponent=rc.element_pattern_exponent, elevation_subgrid_deg=rc.elevation_subgrid_deg,
            margin_deg=rc.fov_margin_deg, angle_gain_exponent=rc.noise_angle_gain_exponent)
        if rc.tdm_tx_slots:
            self.response = self.response.with_tdm(rc.tdm_tx_slots, rc.tdm_compensation)
        self._fixed_clutter_cache: tuple[np.ndarray, np.ndarray] | None = None
        self.wall_permittivity = complex_permittivity(
            rc.wall_permittivity, rc.wall_conductivity_coefficient * rc.precipitation.carrier_ghz **
            rc.wall_conductivity_exponent, rc.precipitation.carrier_ghz)
        self.channel_errors = self._draw_channel_errors(cfg, sequence_index)
        if self.channel_errors is not None:
            self.response = self.response.with_channel_errors(self.channel_errors["elevation"]["matrix"],
                                                              self.channel_errors["azimuth"]["matrix"])
        self.noise_floor = noise_floor(self.grid.range_m, noise_power=rc.noise_power,
                                       highpass_corner_m=rc.if_highpass_corner_m, highpass_order=rc.if_highpass_order,
                                       post_filter_noise_share=rc.post_filter_noise_share,
                                       phase_noise_skirt_db=rc.phase_noise_skirt_db,
                                       phase_noise_skirt_range_m=rc.phase_noise_skirt_range_m)
        self.beam_solid_angle = beam_solid_angle(self.response.elevation.weights, self.response.azimuth.weights)
        self.radar_k = radar_constant(noise_power=rc.noise_power, anchor_rcs_dbsm=rc.anchor_rcs_dbsm,
                                      anchor_range_m=rc.anchor_range_m, anchor_snr_db=rc.anchor_snr_db)
        mats = [cfg.materials[m] for m in MATERIALS]
        self._mat = {k: np.array([getattr(m, k) for m in mats]) for k in
                     ("radar_diffuse", "radar_diffuse_exponent", "radar_specular", "radar_specular_width_deg")}
        self._mat["radar_diffuse"][ASPHALT] *= self.weather.ground_radar_factor

    def _draw_channel_errors(self, cfg: SynthConfig, sequence_index: int) -> dict | None:
        """Residual gain/phase errors and coupling of this sequence's sensor (``None``: the ideal array).

        Per axis: ``{"gain": (N,) complex element gains, "coupling": complex, "matrix": (Q, Q)}``, drawn from
        ``default_rng([seed, sequence, 0, 1])`` (a stream of its own: the scene and frames draw as before).
        """
        rc = cfg.radar
        if rc.channel_gain_error_db <= 0 and rc.channel_phase_error_deg <= 0 and rc.channel_coupling_db is None:
            return None
        rng = np.random.default_rng([cfg.seed, sequence_index, 0, 1])
        out = {}
        for name, ax in (("elevation", self.response.elevation), ("azimuth", self.response.azimuth)):
            g = draw_element_errors(rng, ax.channels, gain_db_rms=rc.channel_gain_error_db / np.sqrt(2),
                                    phase_deg_rms=rc.channel_phase_error_deg / np.sqrt(2))
            c = 0.0 if rc.channel_coupling_db is None else \
                10 ** (rc.channel_coupling_db / 20) * np.exp(1j * rng.uniform(0, 2 * np.pi))
            out[name] = {"gain": g, "coupling": c, "matrix": channel_error_matrix(ax, g, c)}
        return out

    # ------------------------------------------------------------------ indices and poses
    @property
    def description(self) -> str:
        return f"{self.cfg.road},{self.cfg.time_of_day},{self.weather_name}"

    def lidar_index(self, frame: int) -> int:
        return self.first_lidar_index + frame

    def radar_index(self, frame: int) -> int:
        return self.calibration.radar_index(self.lidar_index(frame))

    def frame_time(self, frame: int) -> float:
        return frame / self.cfg.scene.frame_rate_hz

    def ego_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lidar_index (N,) int64, poses (N, 4, 4))``: LiDAR frame → world of every frame."""
        idx = np.array([self.lidar_index(i) for i in range(self.num_frames)], dtype=np.int64)
        return idx, np.stack([self.scene.lidar_pose(self.frame_time(i)) for i in range(self.num_frames)])

    def radar_pose(self, lidar_pose: np.ndarray) -> np.ndarray:
        """4 × 4 radar frame → world (radar axes are parallel to the LiDAR's)."""
        return lidar_pose @ self.calibration.radar_to_lidar

    # ------------------------------------------------------------------ one frame
    def simulate_frame(self, frame: int) -> SimFrame:
        """Simulate frame ``frame`` (0-based) of this sequence."""
        if not 0 <= frame < self.num_frames:
            raise ValueError(f"frame must be in [0, {self.num_frames}), got {frame}")
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        rng = np.random.default_rng([self.cfg.seed, self.sequence_index, 1 + frame])
        t = self.frame_time(frame)
        prims = self.scene.primitives_at(t)
        T_lidar = self.scene.lidar_pose(t)
        li, ri = self.lidar_index(frame), self.radar_index(frame)
        timings["scene"] = time.perf_counter() - t0

        t1 = time.perf_counter()
        points, particles = simulate_lidar(T_lidar, ground=self.scene.ground, prims=prims, cfg=self.cfg.lidar,
                                           columns=self.columns, materials=self.cfg.materials, weather=self.weather,
                                           rng=rng, night=self.cfg.time_of_day == "night", return_particles=True)
        scan = LidarScan(points, sequence=self.sequence, lidar_index=li)
        timings["lidar"] = time.perf_counter() - t1

        t2 = time.perf_counter()
        scatterers, surface, surface_v, surface_track = self.radar_scatterers_with_truth(T_lidar, prims, t, rng)
        timings["scatterers"] = time.perf_counter() - t2
        t3 = time.perf_counter()
        rc = self.cfg.radar
        power = render_power(scatterers, self.grid, self.response, noise_power=self.noise_floor, rng=rng,
                             range_half_width_bins=rc.range_kernel_half_width_bins,
                             range_chunk_bins=rc.range_chunk_bins, volume=self.volume_return(T_lidar, t, rng))
        radar = RadarFrame(power, self.grid, self.sequence, ri)
        timings["render"] = time.perf_counter() - t3

        labels = Labels(self.sequence, ri, li, self.labels_at(T_lidar, t, lidar_xyz=scan.xyz), version="v2.0",
                        timestamp=t)
        timings["total"] = time.perf_counter() - t0
        return SimFrame(self.sequence, li, ri, t, radar, scan, labels, surface, T_lidar, scatterers, timings,
                        np.flatnonzero(particles).astype(np.int64),
                        self.velocity_truth(T_lidar, t, surface_v, surface_track))

    def velocity_truth(self, T_lidar: np.ndarray, t: float, surface_radial_velocity_mps: np.ndarray,
                       surface_track_id: np.ndarray) -> sim_truth.VelocityTruth:
        """The frame's exact motion in the radar frame at ``t``: the radar's velocity (the scatterers' ``v_radar``),
        the surface samples' radial velocities, every object's box-centre velocity and yaw rate."""
        R_radar = self.radar_pose(T_lidar)[:3, :3]  # radar axes → world
        v_radar = self.scene.ego_velocity(t, -self.calibration.translation)
        motion = [object_frame(o, self.scene.road, self.scene.ground, t) for o in self.scene.objects]
        # the box centre is straight above the object's origin: the yaw rate adds nothing to its velocity
        v_obj = np.array([m[2] for m in motion]).reshape(-1, 3)
        return sim_truth.VelocityTruth(v_radar @ R_radar, surface_radial_velocity_mps, surface_track_id,
                                       np.array([o.track_id for o in self.scene.objects], np.int64),
                                       v_obj @ R_radar, np.array([m[3] for m in motion], np.float64))

    def labels_at(self, T_lidar: np.ndarray, t: float, *, lidar_xyz: np.ndarray | None = None,
                  min_points: int = 3) -> list[Box3D]:
        """Boxes (LiDAR frame) of the objects near the radar's field of view at time ``t``.

        With ``lidar_xyz`` (``(N, 3)`` scan points, LiDAR frame), only objects with at least
        ``min_points`` points inside their box are labelled (annotators label what they can see).
        """
        inv = invert(T_lidar)
        yaw = yaw_of(T_lidar)
        to_radar = self.calibration.lidar_to_radar
        max_az = float(np.abs(self.grid.azimuth_deg).max()) + 10.0
        boxes = []
        for obj in self.scene.objects:
            x, y, h = obj.pose2d(self.scene.road, t)
            z = float(self.scene.ground.plane_height(x, y)) + obj.size[2] / 2
            c = (inv @ np.array([x, y, z, 1.0]))[:3]
            c_r = (to_radar @ np.append(c, 1.0))[:3]
            r = float(np.linalg.norm(c_r[:2]))
            az = float(np.degrees(np.arctan2(c_r[1], c_r[0])))
            if r > self.grid.max_range_m + 5.0 or abs(az) > max_az or c_r[0] < -2.0:
                continue
            heading = float(np.angle(np.exp(1j * (float(h) - yaw))))
            if lidar_xyz is not None:
                ch, sh = np.cos(heading), np.sin(heading)
                rel = lidar_xyz - c
                local = np.stack([rel[:, 0] * ch + rel[:, 1] * sh, -rel[:, 0] * sh + rel[:, 1] * ch, rel[:, 2]], 1)
                inside = np.all(np.abs(local) <= np.asarray(obj.size) / 2 + 0.05, axis=1)
                if inside.sum() < min_points:
                    continue
            boxes.append(Box3D(obj.track_id, obj.class_name, c, heading, np.array(obj.size)))
        return boxes

    # ------------------------------------------------------------------ radar scatterers
    def _radar_rays(self, rng: np.random.Generator):
        """Jittered scene-sampling rays, ``rays_per_bin`` per grid bin and axis over the field of view plus
        its margin: radar-frame dirs, exact elevation and azimuth (deg), angular widths (rad)."""
        g, rc = self.grid, self.cfg.radar
        n = rc.rays_per_bin
        _, _, E, A = g.shape
        me = int(np.ceil(rc.fov_margin_deg / abs(g.elevation_step_deg) - 1e-9))
        ma = int(np.ceil(rc.fov_margin_deg / abs(g.azimuth_step_deg) - 1e-9))
        be, ba, je, ja = np.meshgrid(np.arange(-me, E + me), np.arange(-ma, A + ma), np.arange(n), np.arange(n),
                                     indexing="ij")
        be, ba, je, ja = be.ravel(), ba.ravel(), je.ravel(), ja.ravel()
        e_idx = be + (je + rng.random(be.size)) / n - 0.5
        a_idx = ba + (ja + rng.random(ba.size)) / n - 0.5
        _, el, az = g.index_to_polar(0, e_idx, a_idx)
        dirs = polar_to_cartesian(1.0, el, az)
        return dirs, el, az, np.deg2rad(abs(g.elevation_step_deg)) / n, np.deg2rad(abs(g.azimuth_step_deg)) / n

    def radar_scatterers(self, T_lidar: np.ndarray, prims, t: float,
                         rng: np.random.Generator) -> tuple[Scatterers, np.ndarray]:
        """Scatterers of the frame (surfaces, scattering centres, ghosts, clutter, leakage) and the truth
        surface samples (radar frame, inside the grid)."""
        return self.radar_scatterers_with_truth(T_lidar, prims, t, rng)[:2]

    def radar_scatterers_with_truth(self, T_lidar: np.ndarray, prims, t: float, rng: np.random.Generator
                                    ) -> tuple[Scatterers, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`radar_scatterers` plus, row by row beside the surface samples, their true radial velocity
        ``(M,)`` float32 (m/s, positive receding, unaliased) and track id ``(M,)`` int64 (−1 = static world)."""
        rc, g = self.cfg.radar, self.grid
        T_radar = self.radar_pose(T_lidar)
        Rw, o = T_radar[:3, :3], T_radar[:3, 3]
        dirs_r, el_ray, az_ray, d_el, d_az = self._radar_rays(rng)
        dirs_w = dirs_r @ Rw.T
        max_r = g.max_range_m + rc.range_kernel_half_width_bins * g.range_step_m
        hits = cast_rays(o, dirs_w, ground=self.scene.ground, prims=prims, max_range_m=max_r)
        h = np.flatnonzero(hits.hit)
        t_hit, normal, mat, prim, obj = hits.t[h], hits.normal[h], hits.material[h], hits.prim[h], hits.obj[h]
        loss_db = np.zeros(len(h))
        # canopy is partly transparent: rays that hit leaves also reach the next solid surface
        fol_b, fol_c = foliage_mask(prims)
        if rc.foliage_loss_db_per_m > 0 and (fol_b.any() or fol_c.any()):
            fol_ids = np.concatenate([np.flatnonzero(fol_b), prims.num_boxes + np.flatnonzero(fol_c)])
            thru = h[np.isin(hits.prim[h], fol_ids)]
            if thru.size:
                solid, ids = select_primitives(prims, ~fol_b, ~fol_c)
                behind = cast_rays(o, dirs_w[thru], ground=self.scene.ground, prims=solid, max_range_m=max_r)
                bh = np.flatnonzero(behind.hit)
                chord = canopy_path_length(o, dirs_w[thru[bh]], behind.t[bh], prims, fol_b, fol_c)
                bprim = np.where(behind.prim[bh] >= 0, ids[np.maximum(behind.prim[bh], 0)], behind.prim[bh])
                h = np.concatenate([h, thru[bh]])
                t_hit = np.concatenate([t_hit, behind.t[bh]])
                normal = np.concatenate([normal, behind.normal[bh]])
                mat = np.concatenate([mat, behind.material[bh]])
                prim = np.concatenate([prim, bprim])
                obj = np.concatenate([obj, behind.obj[bh]])
                loss_db = np.concatenate([loss_db, 2 * rc.foliage_loss_db_per_m * chord])
        rng_m = t_hit
        u_w = dirs_w[h]
        p_w = o + u_w * rng_m[:, None]
        p_r = dirs_r[h] * rng_m[:, None]
        el_h, az_h = el_ray[h], az_ray[h]
        cos_i = np.abs(np.einsum("ij,ij->i", normal, u_w))
        truth = loss_db <= 10.0  # radar-visible truth: first hits and surfaces behind thin canopy
        in_truth = truth & g.fov_mask(p_r)
        surface = p_r[in_truth].astype(np.float32)

        # velocity of each hit point (rigid motion of its primitive), and of the radar
        v_w = np.zeros_like(p_w)
        moving = obj >= 0
        if moving.any():  # prim ids index boxes first, then cylinders
            pid = prim[moving]
            centre = np.concatenate([prims.box_center, prims.cyl_base])[pid]
            vel = np.concatenate([prims.box_velocity, prims.cyl_velocity])[pid]
            wz = np.concatenate([prims.box_yaw_rate, prims.cyl_yaw_rate])[pid]
            rel = p_w[moving] - centre
            v_w[moving] = vel + wz[:, None] * np.stack([-rel[:, 1], rel[:, 0], np.zeros(len(rel))], 1)
        v_radar = self.scene.ego_velocity(t, -self.calibration.translation)
        v_rad = np.einsum("ij,ij->i", v_w - v_radar, u_w)
        track_ids = np.array([o.track_id for o in self.scene.objects] + [-1], np.int64)  # obj −1 → the last: −1
        surface_v, surface_track = v_rad[in_truth].astype(np.float32), track_ids[obj[in_truth]]

        # radar cross-section of each ray's patch and the received power
        sigma0 = backscatter_coefficient(cos_i, diffuse=self._mat["radar_diffuse"][mat],
                                         diffuse_exponent=self._mat["radar_diffuse_exponent"][mat],
                                         specular=self._mat["radar_specular"][mat],
                                         specular_width_deg=self._mat["radar_specular_width_deg"][mat])
        solid_angle = d_el * d_az * np.cos(np.deg2rad(el_h))
        area = rng_m ** 2 * solid_angle / np.maximum(cos_i, 0.05)
        power = self._received_power(sigma0 * area, rng_m) * 10 ** (-loss_db / 10)

        # Patches far below the noise floor are invisible: drop them (and never split a patch into
        # sub-scatterers weaker than that floor). Sub-scatterers share the patch power.
        floor = rc.noise_power * 10 ** (rc.min_scatterer_snr_db / 10)
        keep = power >= floor
        rng_m, v_rad, cos_i, power, mat = rng_m[keep], v_rad[keep], cos_i[keep], power[keep], mat[keep]
        p_w, v_w, prim, el_h, az_h = p_w[keep], v_w[keep], prim[keep], el_h[keep], az_h[keep]
        n_max = np.clip(np.floor(power / floor), 1, rc.max_footprint_scatterers)
        src, r_sub = footprint_spread(rng_m, cos_i, max(d_el, d_az), g.range_step_m, n_max, rng)
        counts = np.bincount(src, minlength=len(rng_m))
        primary = Scatterers(r_sub, v_rad[src], el_h[src], az_h[src], power[src] / counts[src],
                             np.full(len(src), KIND_SURFACE, np.int8))
        centres, c_pw, c_vw, c_power, c_kind = self._object_centres(prims, t, o, Rw, v_radar)
        parts = [primary, centres]
        strong = (power > rc.noise_power * 10 ** (rc.ghost_min_snr_db / 10)) & (mat != ASPHALT)
        c_strong = (c_power > rc.noise_power * 10 ** (rc.ghost_min_snr_db / 10)) & np.isin(c_kind, (KIND_CENTRE, KIND_WHEEL))
        g_pw = np.concatenate([p_w[strong], c_pw[c_strong]])
        g_vw = np.concatenate([v_w[strong], c_vw[c_strong]])
        g_power = np.concatenate([power[strong], c_power[c_strong]])
        g_prim = np.concatenate([prim[strong], np.full(int(c_strong.sum()), -3, np.int64)])
        parts.append(self._ground_ghosts(g_pw, g_vw, g_power, o, Rw, v_radar))
        parts.append(self._wall_ghosts(g_pw, g_vw, g_power, g_prim, prims, o, Rw, v_radar))
        db = strong & (power > rc.noise_power * 10 ** ((rc.ghost_min_snr_db - rc.double_bounce_gain_db) / 10))
        parts.append(Scatterers(2 * rng_m[db], 2 * v_rad[db], el_h[db], az_h[db],
                                power[db] * 10 ** (rc.double_bounce_gain_db / 10),
                                np.full(int(db.sum()), KIND_DOUBLE_BOUNCE, np.int8)))
        parts.append(self._clutter(rng, Rw, v_radar, o))
        return Scatterers.concat(parts), surface, surface_v, surface_track

    def _received_power(self, sigma: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """``K σ / R⁴`` with the weather's two-way loss (path attenuation + wet radome) and the IF high-pass."""
        rc = self.cfg.radar
        loss_db = path_loss_db(range_m, self.weather, rc.precipitation)
        return (self.radar_k * sigma / np.maximum(range_m, 0.5) ** 4 * 10 ** (-loss_db / 10) *
                highpass_gain(range_m, rc.if_highpass_corner_m, rc.if_highpass_order))

    def _object_centres(self, prims, t: float, o: np.ndarray, Rw: np.ndarray, v_radar: np.ndarray):
        """Scattering centres of the objects (aspect-dependent RCS, visible if the line of sight is open)
        and the chassis seen via the ground bounce under cars and trucks.

        Returns ``(Scatterers, p_world (N, 3), v_world (N, 3), power (N,), kind (N,))``.
        """
        rc = self.cfg.radar
        pos, vel, sig, kind = [], [], [], []
        max_r = self.grid.max_range_m + 10.0
        for obj in self.scene.objects:
            centres = rc.scattering_centres.get(obj.class_name)
            origin, heading, v0, yaw_rate = object_frame(obj, self.scene.road, self.scene.ground, t)
            if np.linalg.norm(origin[:2] - o[:2]) > max_r:
                continue
            c, s = np.cos(heading), np.sin(heading)
            Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            local = []
            if centres:
                p_loc, face, rcs, width = centre_positions(obj.size, centres)
                to_radar = (o - (origin + p_loc @ Rz.T)) @ Rz  # object frame
                aspect = np.degrees(np.arctan2(to_radar[:, 1], to_radar[:, 0]))
                local.append((p_loc, centre_rcs(aspect, face, rcs, width), KIND_CENTRE))
            if obj.class_name in ("Sedan", "Bus or Truck") and rc.underbody_points > 0:
                L = obj.size[0]
                xs = (np.arange(rc.underbody_points) + 0.5) / rc.underbody_points - 0.5
                p_loc = np.stack([xs * 0.7 * L, np.zeros_like(xs), np.full_like(xs, 0.3)], 1)
                local.append((p_loc, np.full(len(xs), 10 ** (rc.underbody_rcs_dbsm / 10)), KIND_UNDERBODY))
            class_gain = 10 ** (rc.rcs_class_gain_db.get(obj.class_name, 0.0) / 10)
            if class_gain != 1.0:
                local = [(p_loc, sigma * class_gain, k) for p_loc, sigma, k in local]
            if rc.micro_doppler_wheels and centres and local and local[0][2] == KIND_CENTRE:
                local[0:1] = self._wheel_rims(centres, *local[0][:2], heading, v0, t)
            for entry in local:
                p_loc, sigma, k = entry[:3]
                p = origin + p_loc @ Rz.T
                v = v0 + yaw_rate * np.stack([-(p - origin)[:, 1], (p - origin)[:, 0], np.zeros(len(p))], 1)
                if len(entry) > 3:  # wheel rim points: their velocity relative to the hub (object frame)
                    v = v + entry[3] @ Rz.T
                pos.append(p)
                vel.append(v)
                sig.append(sigma)
                kind.append(np.full(len(p), k, np.int8))
        if not pos:
            return Scatterers.empty(), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int8)
        p_w, v_w, sigma, kind = np.concatenate(pos), np.concatenate(vel), np.concatenate(sig), np.concatenate(kind)
        gnd = self.scene.ground
        n = gnd.normal
        under = kind == KIND_UNDERBODY
        # under the body the path runs radar → ground → chassis (and back): the chassis' mirror image
        p_img = p_w.copy()
        p_img[under] = p_w[under] - 2 * ((p_w[under] @ n) - gnd.z0 * n[2])[:, None] * n
        v_img = v_w.copy()
        v_img[under] = v_w[under] - 2 * (v_w[under] @ n)[:, None] * n
        rel = p_img - o
        dist = np.linalg.norm(rel, axis=1)
        live = (sigma > 0) & (dist > 0.5)
        # open line of sight: the first solid hit towards a centre is within 0.4 m of it (its own body's
        # corner counts); towards a chassis image it is the ground (the bounce point before the body).
        # Canopy on the way costs its two-way loss per metre.
        u = rel / np.maximum(dist, 1e-9)[:, None]
        fol_b, fol_c = foliage_mask(prims)
        solid, _ = select_primitives(prims, ~fol_b, ~fol_c)
        hits = cast_rays(o, u, ground=gnd, prims=solid, max_range_m=max_r + 5.0)
        seen = np.where(under, hits.prim == -1, hits.t >= dist - 0.4)
        ok = live & seen
        gain = np.where(under, 10 ** (rc.ground_bounce_gain_db / 10), 1.0)
        if rc.foliage_loss_db_per_m > 0 and (fol_b.any() or fol_c.any()) and ok.any():
            chord = canopy_path_length(o, u[ok], np.where(under, hits.t, dist)[ok], prims, fol_b, fol_c)
            gain[ok] *= 10 ** (-2 * rc.foliage_loss_db_per_m * chord / 10)
        power = self._received_power(sigma * gain, dist)
        ok &= power >= rc.noise_power * 10 ** (rc.min_scatterer_snr_db / 10)
        r_, el, az = cartesian_to_polar(rel[ok] @ Rw)
        v_rad = np.einsum("ij,ij->i", v_img[ok] - v_radar, u[ok])
        sc = Scatterers(r_, v_rad, el, az, power[ok], kind[ok])
        return sc, p_w[ok], v_w[ok], power[ok], kind[ok]

    def _wheel_rims(self, centres, p_loc: np.ndarray, sigma: np.ndarray, heading: float, v0: np.ndarray,
                    t: float) -> list[tuple]:
        """Split the wheel centres (name containing "wheel") of a moving object into rim points (object frame).

        Returns ``[(p_loc, sigma, KIND_CENTRE), (rim p_loc, rim sigma, KIND_WHEEL, rim dv)]``, ``dv`` the rim
        points' velocity relative to the hub, ``s (cos α, 0, −sin α)`` (α from the top, ``s`` the signed
        forward speed); the rim angles advance with the distance rolled. Standing objects keep their centres.
        """
        names = [c.name for c in centres for _ in range(2 if c.mirror else 1)]
        wheel = np.array(["wheel" in n for n in names])
        speed = float(v0 @ np.array([np.cos(heading), np.sin(heading), 0.0]))
        if not wheel.any() or abs(speed) < 0.1:
            return [(p_loc, sigma, KIND_CENTRE)]
        m = self.cfg.radar.wheel_rim_points
        hub, s_hub = p_loc[wheel], sigma[wheel]
        radius = np.maximum(hub[:, 2], 0.05)  # hub height = wheel radius
        rolled = speed * t / radius  # rotation angle (rad)
        alpha = (2 * np.pi * np.arange(m)[None, :] / m + rolled[:, None]).ravel()  # (W·m,)
        r = np.repeat(radius, m)
        rim = np.repeat(hub, m, axis=0) + np.stack([np.sin(alpha) * r, np.zeros_like(r), np.cos(alpha) * r], 1)
        dv = speed * np.stack([np.cos(alpha), np.zeros_like(alpha), -np.sin(alpha)], 1)
        return [(p_loc[~wheel], sigma[~wheel], KIND_CENTRE), (rim, np.repeat(s_hub / m, m), KIND_WHEEL, dv)]

    def _image_scatterers(self, p_img: np.ndarray, v_img: np.ndarray, power: np.ndarray, o: np.ndarray,
                          Rw: np.ndarray, v_radar: np.ndarray, kind: int) -> Scatterers:
        """Scatterers at mirror-image positions (world) seen by the real radar."""
        rel = p_img - o
        r, el, az = cartesian_to_polar(rel @ Rw)  # world → radar frame (rows · R = R^T p)
        u = rel / np.maximum(r, 1e-6)[:, None]
        keep = self.response.inside(el, az)
        v_rad = np.einsum("ij,ij->i", v_img - v_radar, u)
        return Scatterers(r[keep], v_rad[keep], el[keep], az[keep], power[keep],
                          np.full(int(keep.sum()), kind, np.int8))

    def _ground_ghosts(self, p_w, v_w, power, o, Rw, v_radar) -> Scatterers:
        """Mirror images through the mean ground plane (target → ground → radar paths)."""
        gnd = self.scene.ground
        n = gnd.normal
        d = gnd.z0 * n[2]
        p_img = p_w - 2 * ((p_w @ n) - d)[:, None] * n
        v_img = v_w - 2 * (v_w @ n)[:, None] * n
        r = np.linalg.norm(p_w - o, axis=1)
        r_img = np.linalg.norm(p_img - o, axis=1)
        gain = 10 ** (self.cfg.radar.ground_bounce_gain_db / 10) * (r / np.maximum(r_img, 1e-6)) ** 4
        return self._image_scatterers(p_img, v_img, power * gain, o, Rw, v_radar, KIND_GROUND_GHOST)

    def _wall_ghosts(self, p_w, v_w, power, prim_id, prims, o, Rw, v_radar) -> Scatterers:
        """Mirror images behind the largest nearby building walls (specular point must lie on the wall)."""
        rc = self.cfg.radar
        out = []
        if rc.max_wall_mirrors == 0 or prims.num_boxes == 0 or len(p_w) == 0:
            return Scatterers.concat([Scatterers.empty()])
        big = np.flatnonzero((prims.box_material == CONCRETE) & (prims.box_size[:, 0] > 6.0) &
                             (prims.box_size[:, 2] > 2.0) & (prims.box_object < 0))
        if big.size:
            dist = np.linalg.norm(prims.box_center[big, :2] - o[:2], axis=1)
            big = big[np.argsort(dist)][: rc.max_wall_mirrors]
            big = big[np.linalg.norm(prims.box_center[big, :2] - o[:2], axis=1) < 60.0]
        for b in big:
            c, sz, yaw = prims.box_center[b], prims.box_size[b], float(prims.box_yaw[b])
            ex = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            ey = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
            side = 1.0 if (o - c) @ ey > 0 else -1.0
            n = side * ey
            q0 = c + n * sz[1] / 2
            dist = (p_w - q0) @ n
            ok = (dist > 0.05) & (prim_id != b)
            p_img = p_w - 2 * dist[:, None] * n
            denom = (p_img - o) @ n
            lam = ((q0 - o) @ n) / np.where(np.abs(denom) < 1e-9, np.nan, denom)
            spec = o + lam[:, None] * (p_img - o)
            along = (spec - c) @ ex
            z = spec[:, 2]
            ok &= (np.abs(along) <= sz[0] / 2) & (z >= c[2] - sz[2] / 2) & (z <= c[2] + sz[2] / 2)
            ok &= (lam > 0) & (lam < 1)
            if ok.any():
                v_img = v_w[ok] - 2 * (v_w[ok] @ n)[:, None] * n
                r = np.linalg.norm(p_w[ok] - o, axis=1)
                r_img = np.linalg.norm(p_img[ok] - o, axis=1)
                if rc.multipath_fresnel:  # two reflections at each path's own incidence angle on the wall
                    cos_i = np.abs((p_img[ok] - o) @ n) / np.maximum(r_img, 1e-9)
                    gain = np.abs(fresnel_te(cos_i, self.wall_permittivity)) ** 4 * (r / r_img) ** 4
                else:
                    gain = 10 ** (rc.wall_mirror_gain_db / 10) * (r / r_img) ** 4
                out.append(self._image_scatterers(p_img[ok], v_img, power[ok] * gain, o, Rw, v_radar,
                                                  KIND_WALL_GHOST))
        return Scatterers.concat(out or [Scatterers.empty()])

    def _clutter(self, rng: np.random.Generator, Rw: np.ndarray, v_radar: np.ndarray,
                 o: np.ndarray | None = None) -> Scatterers:
        """Diffuse point clutter (exponential RCS, uniform in range and field of view) and Tx→Rx leakage.

        Weather does not add points here: precipitation is a volume return (:meth:`volume_return`).
        """
        rc, g = self.cfg.radar, self.grid
        _, _, E, A = g.shape
        if rc.clutter_fixed_in_world:
            clutter = self._fixed_clutter(o, Rw, v_radar)
        else:
            n = int(rng.poisson(rc.volume_clutter_density_per_m * g.max_range_m))
            r = rng.uniform(2.0, g.max_range_m, n)
            e_idx = rng.uniform(-0.5, E - 0.5, n)
            a_idx = rng.uniform(-0.5, A - 0.5, n)
            _, el, az = g.index_to_polar(0, e_idx, a_idx)
            u_w = polar_to_cartesian(1.0, el, az) @ Rw.T
            sigma = rng.exponential(10 ** (rc.volume_clutter_rcs_dbsm / 10), n)
            clutter = Scatterers(r, -(u_w @ v_radar), el, az, self._received_power(sigma, r),
                                 np.full(n, KIND_CLUTTER, np.int8))
        leak = Scatterers(np.array([0.05]), np.array([0.0]), np.zeros(1), np.zeros(1),
                          np.array([rc.noise_power * 10 ** (rc.leakage_power_db / 10)]),
                          np.array([KIND_LEAKAGE], np.int8))
        return Scatterers.concat([clutter, leak])

    def fixed_clutter_points(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xyz (N, 3) world, rcs (N,) m²)``: this sequence's clutter fixed in the world (``clutter_fixed_in_world``).

        Drawn once from ``default_rng([seed, sequence, 0, 2])`` over the ego path's bounding box grown by the
        grid's range, uniform on the ground and ``0 … clutter_height_max_m`` above it. Areal density
        ``ρ = n_per_m · R / (θ_A R² / 2)``: the configured mean count per frame over the view's ground sector.
        """
        if self._fixed_clutter_cache is None:
            rc, g = self.cfg.radar, self.grid
            rng = np.random.default_rng([self.cfg.seed, self.sequence_index, 0, 2])
            R = g.max_range_m
            az = np.deg2rad(np.abs(g.azimuth_deg).max() + abs(g.azimuth_step_deg) / 2)
            density = rc.volume_clutter_density_per_m * R / (az * R * R)  # per m² (sector 2·az·R²/2)
            path = np.stack([self.scene.lidar_pose(self.frame_time(i))[:2, 3] for i in range(self.num_frames)])
            lo, hi = path.min(axis=0) - R, path.max(axis=0) + R
            n = int(rng.poisson(density * float(np.prod(hi - lo))))
            xy = lo + rng.random((n, 2)) * (hi - lo)
            z = self.scene.ground.plane_height(xy[:, 0], xy[:, 1]) + rng.uniform(0.0, rc.clutter_height_max_m, n)
            rcs = rng.exponential(10 ** (rc.volume_clutter_rcs_dbsm / 10), n)
            self._fixed_clutter_cache = (np.c_[xy, z], rcs)
        return self._fixed_clutter_cache

    def _fixed_clutter(self, o: np.ndarray, Rw: np.ndarray, v_radar: np.ndarray) -> Scatterers:
        """The fixed clutter points seen from the radar at ``o`` (world) with axes ``Rw``: static scatterers."""
        xyz, rcs = self.fixed_clutter_points()
        rel = xyz - o
        r, el, az = cartesian_to_polar(rel @ Rw)
        keep = (r >= 2.0) & (r <= self.grid.max_range_m) & self.response.inside(el, az)
        u_w = rel[keep] / r[keep, None]
        return Scatterers(r[keep], -(u_w @ v_radar), el[keep], az[keep], self._received_power(rcs[keep], r[keep]),
                          np.full(int(keep.sum()), KIND_CLUTTER, np.int8))

    def volume_return(self, T_lidar: np.ndarray, t: float, rng: np.random.Generator) -> VolumeReturn | None:
        """Precipitation backscatter of the frame (``None`` in dry weather): ``∝ r⁻²`` per cell, with the
        two-way path and radome loss and the IF high-pass, spread over Doppler by the falling particles."""
        rc, g, w = self.cfg.radar, self.grid, self.weather
        eta = volume_reflectivity(w, rc.precipitation)
        if eta <= 0:
            return None
        pr = rc.precipitation
        r = g.range_m
        power = volume_power_per_bin(r, radar_k=self.radar_k, eta=eta, solid_angle_sr=self.beam_solid_angle,
                                     range_step_m=g.range_step_m, loss_db=path_loss_db(r, w, pr))
        power = power * highpass_gain(r, rc.if_highpass_corner_m, rc.if_highpass_order)
        snow_share = w.snow_rate_mm_per_h / max(w.snow_rate_mm_per_h + w.rain_rate_mm_per_h, 1e-12)
        fall = snow_share * pr.snow_fall_speed_mps + (1 - snow_share) * pr.rain_fall_speed_mps
        T_radar = self.radar_pose(T_lidar)
        share = doppler_share(g, radar_velocity_world=self.scene.ego_velocity(t, -self.calibration.translation),
                              R_world_from_radar=T_radar[:3, :3], fall_speed_mps=fall,
                              spread_mps=pr.fall_speed_spread_mps, rng=rng)
        return VolumeReturn(power, share)


# ---------------------------------------------------------------------------------------- writing
def frame_paths(root: str | Path, sim: SequenceSimulator, frame: int) -> dict[str, Path]:
    """The files that make frame ``frame`` complete (written in this order; labels last, so a
    half-written frame is never a *labelled* frame for readers)."""
    from denserradar.io.kradar import LABEL_DIR, LIDAR_DIR, RADAR_DIR
    from denserradar.io.labels import label_file_name

    seq_root = Path(root) / sim.sequence
    ri, li = sim.radar_index(frame), sim.lidar_index(frame)
    return {"surface": sim_truth.surface_path(seq_root, ri),
            "lidar": seq_root / LIDAR_DIR / f"{LIDAR_DIR}_{li:05d}.pcd",
            "radar": seq_root / RADAR_DIR / f"tesseract_{ri:05d}.mat",
            "labels": seq_root / LABEL_DIR / label_file_name(ri, li)}


def frame_complete(root: str | Path, sim: SequenceSimulator, frame: int) -> bool:
    return all(p.is_file() for p in frame_paths(root, sim, frame).values())


def open_writer(root: str | Path, sim: SequenceSimulator):
    """The K-Radar writer of ``sim``'s sequence; also writes the ego poses and time stamps."""
    from denserradar.io.kradar import KRadarWriter

    cfg = sim.cfg
    writer = KRadarWriter(root, sim.sequence, grid=sim.grid, calibration=sim.calibration,
                          description=sim.description, mat_version="v5",
                          tensor_dtype=np.dtype(cfg.tensor_dtype), lidar_binary=cfg.lidar_binary)
    lidar_index, poses = sim.ego_poses()
    sim_truth.write_ego_poses(Path(root) / sim.sequence, lidar_index, poses)
    times = [(sim.lidar_index(i), sim.frame_time(i)) for i in range(sim.num_frames)]
    writer.write_time_info("os2-64", times)
    writer.write_time_info("radar", [(sim.radar_index(i), t) for i, (_, t) in enumerate(times)])
    return writer


def particle_rows_as_read(points: np.ndarray, particle_rows: np.ndarray) -> np.ndarray:
    """Particle rows renumbered as :func:`denserradar.io.pcd.read_pcd` returns the scan (it drops no-return
    rows at the origin, as K-Radar's devkit does)."""
    from denserradar.io.pcd import ORIGIN_TOLERANCE_M

    xyz = points[:, :3]
    kept = np.isfinite(xyz).all(axis=1) & ~((np.abs(xyz[:, 0]) <= ORIGIN_TOLERANCE_M) &
                                            (np.abs(xyz[:, 1]) <= ORIGIN_TOLERANCE_M))
    row_as_read = np.cumsum(kept) - 1
    rows = np.asarray(particle_rows, dtype=np.int64)
    return row_as_read[rows[kept[rows]]].astype(np.int64)


def write_frame(writer, root: str | Path, frame: SimFrame) -> None:
    """Write one simulated frame (each file atomically; labels last)."""
    sim_truth.write_surface(Path(root) / frame.sequence, frame.radar_index, frame.surface)
    if frame.velocity is not None:
        sim_truth.write_velocity(Path(root) / frame.sequence, frame.radar_index, frame.velocity)
    sim_truth.write_lidar_particles(Path(root) / frame.sequence, frame.lidar_index,
                                    particle_rows_as_read(frame.lidar.points, frame.lidar_particles))
    writer.write_lidar(frame.lidar)
    writer.write_radar(frame.radar)
    writer.write_labels(frame.labels)


def _synth_setup(root: str, cfg_json: str, torch_threads: int | None) -> dict:
    """The state of a process of a synth batch (:func:`denserradar.io.batch.map_frames`): the config and
    a cache of the sequences' simulators (one at a time)."""
    if torch_threads is not None:
        import torch

        torch.set_num_threads(torch_threads)
    return {"root": root, "cfg": SynthConfig.model_validate_json(cfg_json), "sims": {}}


def _synth_task(state: dict, task: tuple[int, list[int], bool], tick) -> list[FrameResult]:
    sequence_index, frames, strict = task
    sims = state["sims"]
    if sequence_index not in sims:
        sims.clear()
        sims[sequence_index] = SequenceSimulator(state["cfg"], sequence_index=sequence_index)
    return synthesize_frames(state["root"], sims[sequence_index], frames, strict=strict, tick=tick)


def synthesize_frames(root: str | Path, sim: SequenceSimulator, frames: list[int], *, strict: bool = False,
                      tick=None) -> list[FrameResult]:
    """Simulate and write ``frames`` of one sequence, skipping complete ones (one task of a batch).

    Returns one :class:`~denserradar.io.batch.FrameResult` per frame (key ``seq/RRRRR``, status ``done``,
    ``skipped`` or ``failed``)."""
    writer = None
    results = []
    for i in frames:
        key = f"{sim.sequence}/{sim.radar_index(i):05d}"
        if frame_complete(root, sim, i):
            results.append(FrameResult(key, "skipped"))
        else:
            t0 = time.perf_counter()
            try:
                if writer is None:
                    from denserradar.io.kradar import KRadarWriter

                    writer = KRadarWriter(root, sim.sequence, grid=sim.grid, calibration=sim.calibration,
                                          description=sim.description, mat_version="v5",
                                          tensor_dtype=np.dtype(sim.cfg.tensor_dtype),
                                          lidar_binary=sim.cfg.lidar_binary)
                write_frame(writer, root, sim.simulate_frame(i))
                results.append(FrameResult(key, "done", seconds=time.perf_counter() - t0))
            except Exception as exc:  # a bad frame is reported, the batch goes on (unless strict or a full disk)
                if strict or is_disk_error(exc):
                    raise
                results.append(FrameResult(key, "failed", error=f"{type(exc).__name__}: {exc}",
                                           seconds=time.perf_counter() - t0))
        if tick is not None:
            tick(1)
    return results


META_FILE = "meta.json"
# What `synth` writes into OUT (all that `overwrite` removes): meta.json, the axis files, the sequences 1, 2, ...
OUTPUT_ENTRIES = (META_FILE, "*.mat", "realism.json", "[0-9]*/")


def prepare_dataset(out: str | Path, cfg: SynthConfig, *, overwrite: bool = False) -> list[SequenceSimulator]:
    """Create ``out`` (axis files, ``meta.json`` with config + hash, each sequence's calibration,
    description, ego poses and time stamps). Refuses an ``out`` made with a different config, or holding
    more sequences than ``cfg.sequences``, unless ``overwrite`` (which removes it, or the extra sequences);
    sequences added to an existing dataset are announced on stderr."""
    import sys

    from denserradar.config import config_hash
    from denserradar.errors import ConfigError
    from denserradar.io.batch import claim_output, write_meta

    out = Path(out)
    cfg_dict = cfg.model_dump(mode="json")
    # More sequences may be added on a rerun (each sequence's world depends on its index only), and a
    # rerun says so; the number of frames is part of the world (the scene is drawn for the sequence's
    # duration), so `--frames 10` then `--frames 11` is refused instead of giving a different world.
    physics = world_hash_fields({k: v for k, v in cfg_dict.items() if k != "sequences"})  # new effects off: old hash
    h = config_hash(physics)
    old = claim_output(out, h, command="synth", overwrite=overwrite, owns=OUTPUT_ENTRIES)
    had = len((old or {}).get("sequences") or {}) or int((old or {}).get("config", {}).get("sequences") or 0)
    if had > cfg.sequences:  # fewer sequences: meta.json would no longer describe the folder
        if not overwrite:
            raise ConfigError(f"{out} holds a simulated dataset of {had} sequences, not {cfg.sequences}; rerun with "
                              f"--n-sequences {had} to resume it, choose another output folder, or pass --overwrite "
                              f"to delete sequences {cfg.sequences + 1}-{had}")
        for i in range(cfg.sequences + 1, had + 1):
            shutil.rmtree(out / str(i), ignore_errors=True)
    elif 0 < had < cfg.sequences:
        added = f"{had + 1}" if had + 1 == cfg.sequences else f"{had + 1}-{cfg.sequences}"
        print(f"adding sequence{'s' if had + 1 < cfg.sequences else ''} {added} to {out} (a dataset of {had} "
              f"sequence{'s' if had > 1 else ''})", file=sys.stderr, flush=True)
    sims = [SequenceSimulator(cfg, sequence_index=i) for i in range(cfg.sequences)]
    for sim in sims:
        open_writer(out, sim)
    write_meta(out, {"generator": "denserradar synth", "config": cfg_dict, "config_hash": h,
                           "grid": sims[0].grid.to_dict(),
                           "sequences": {s.sequence: {"weather": s.weather_name, "frames": s.num_frames,
                                                      "first_radar_index": s.radar_index(0),
                                                      "calibration": {"frame_diff": s.calibration.frame_diff,
                                                                      "dx": s.calibration.dx,
                                                                      "dy": s.calibration.dy}}
                                         for s in sims}})
    return sims


def synthesize_dataset(out: str | Path, *, sequences: int = 2, frames: int = 40, preset: str = "mini",
                       seed: int = 0, weather: str = "normal", workers: int = 1, strict: bool = False,
                       config: SynthConfig | None = None, progress: bool = False,
                       overwrite: bool = False) -> list[FrameResult]:
    """Simulate a dataset in K-Radar's layout under ``out`` (resumable, deterministic).

    Args:
        out: dataset root (created); sequences go to ``out/1``, ``out/2``, …
        sequences, frames, preset, seed, weather: override these fields of ``config``.
        config: physics and scene parameters (default: :class:`SynthConfig` defaults).
        workers: processes (frames of different sequences and chunks run in parallel).
        strict: stop at the first failing frame instead of reporting it.
        progress: show a progress bar (frames).
        overwrite: when ``out`` holds a dataset of another config, remove it (:data:`OUTPUT_ENTRIES`); when
            it holds more sequences than ``sequences``, remove the extra ones.

    Returns:
        One :class:`~denserradar.io.batch.FrameResult` per frame (done / skipped / failed), in order.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    base = config or SynthConfig()
    cfg = base.model_copy(update={"sequences": sequences, "frames": frames, "preset": preset, "seed": seed,
                                  "weather": weather})
    cfg = SynthConfig.model_validate(cfg.model_dump())  # re-validate the overrides
    cfg.check_weather(weather)
    prepare_dataset(out, cfg, overwrite=overwrite)
    chunk = max(1, min(10, frames // max(1, workers) or 1))
    tasks = [(s, list(range(f, min(frames, f + chunk))), strict) for s in range(sequences)
             for f in range(0, frames, chunk)]
    outcomes = map_frames(_synth_task, tasks, setup=_synth_setup,
                          setup_args=(str(out), cfg.model_dump_json(), 1 if workers > 1 else None), workers=workers,
                          key=lambda t: f"{t[0] + 1}:{t[1][0]}-{t[1][-1]}", size=lambda t: len(t[1]), strict=True,
                          progress=progress, desc="synth")
    return [r for o in outcomes for r in o.value]
