"""The dense ground-truth pipeline (paper Sec. III-B), one frame at a time or a whole dataset.

Per LiDAR scan (computed once per sequence and cached while any window needs it, :meth:`prepare_scan`):
static/dynamic split by the boxes, ground removal on the static part, LOAM features, odometry pose.
Per labelled radar frame k (:meth:`process_frame`): static + dynamic stitching of frames k−t … k+t,
transform to the radar frame, voxelisation on ``grid.upsampled(factor)``, visibility, radar gate, and
(``velocity: true``) each occupied voxel's radial velocity (:mod:`denserradar.gt.velocity`).

Example (a notebook)::

    from denserradar.gt.config import GTConfig
    from denserradar.gt.pipeline import GTPipeline
    from denserradar.io.dataset import open_dataset
    seq = open_dataset("data/sim")[0]
    pipe = GTPipeline(GTConfig(window=10))
    frame = pipe.process_frame(seq, seq.labelled_radar_indices()[15])
    frame.occupied.shape, frame.counts
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from denserradar.config import config_hash
from denserradar.errors import DenserRadarError
from denserradar.geometry.grid import RadarGrid
from denserradar.geometry.se3 import invert
from denserradar.gt.config import GTConfig
from denserradar.gt.features import Features, extract_features, voxel_thin
from denserradar.gt.gate import apply_gate, gate_cells_from_power, parse_gate
from denserradar.gt.ground import GroundRemover
from denserradar.gt.odometry import KissIcpOdometry, LoamIcpOdometry, PoseTable
from denserradar.gt.registration import MapIcpOdometry, voxel_downsample
from denserradar.gt.split import split_scan
from denserradar.gt.stitch import stitch_dynamic, stitch_static, transform_f32
from denserradar.gt.velocity import MotionSample, frame_motion, point_radial_velocity, voxel_velocity
from denserradar.gt.visibility import first_return, visible_until
from denserradar.gt.voxelize import fov_prefilter, point_cells, unique_cells
from denserradar.gt.weather import (
    azimuth_resolution_from_rings,
    dror_outliers,
    dror_outliers_organised,
    elevation_resolution_from_rings,
    removal_scores,
    fog_outliers,
    weather_is_fog,
    weather_wants_filter,
)
from denserradar.io import sim_truth


@dataclass
class ScanParts:
    """What a LiDAR scan contributes to every window it belongs to (LiDAR frame, m).

    Attributes:
        lidar_index: the scan's index.
        static_xyz: ``(S, 3)`` float32 static non-ground points (thinned by ``stitch_voxel_m``).
        object_points: ``track_id → (K, 3)`` float32 object points in their box frame.
        observed_xyz: ``(N, 3)`` float32 every kept return (ground included), for visibility.
        features: LOAM features (``None`` unless the odometry uses them).
        registration_xyz: ``(R, 3)`` float32 static points, ground included, on the map grid (``map-icp``
            only, else ``None``).
        ground_xyz: ``(G, 3)`` float32 the ground returns (for visibility: behind them lies the earth).
        counts: points per part; timings: seconds per stage.
    """

    lidar_index: int
    static_xyz: np.ndarray
    object_points: dict[int, np.ndarray]
    observed_xyz: np.ndarray
    features: Features | None
    registration_xyz: np.ndarray | None = None
    ground_xyz: np.ndarray | None = None
    counts: dict[str, int] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class GTFrame:
    """The ground truth of one radar frame.

    Attributes:
        occupied: ``(M, 3)`` int16 gated occupied (range, elevation, azimuth) cells of the GT grid.
        occupied_ungated: ``(M0, 3)`` int16 occupied cells before the radar gate.
        visible_until: ``(E', A')`` int16 observed range cells per ray of the GT grid.
        stitched_xyz: ``(P, 3)`` float32 stitched points in the radar frame, inside the field of view.
        counts: stitched points (static, dynamic), occupied before/after the gate, window frames, ...
        timings: seconds per stage (this frame's share: stitching, voxelisation, gate, visibility).
        quality: voxel precision/recall against the simulator's surfaces when present.
        radial_velocity_mps: ``(M,)`` float32 radial velocity of each ``occupied`` row (m/s, positive receding,
            unaliased, NaN unknown; :mod:`denserradar.gt.velocity`), ``None`` with ``velocity: false``.
        velocity_source: ``(M,)`` int64 whose points gave each voxel's velocity: −1 the static world, else the
            track id (−2 none); not saved (diagnostics).
    """

    sequence: str
    radar_index: int
    lidar_index: int
    occupied: np.ndarray
    occupied_ungated: np.ndarray
    visible_until: np.ndarray
    stitched_xyz: np.ndarray
    counts: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    quality: dict = field(default_factory=dict)
    radial_velocity_mps: np.ndarray | None = None
    velocity_source: np.ndarray | None = None

    def meta(self) -> dict:
        """The ``meta`` JSON saved with the frame."""
        return {"sequence": self.sequence, "radar_index": self.radar_index, "lidar_index": self.lidar_index,
                **self.counts, **{f"quality_{k}": v for k, v in self.quality.items()}}


class _SequenceState:
    """Per-sequence caches: prepared scans, odometry backend and the poses it produced."""

    def __init__(self, sequence, frames: list[int]):
        self.sequence = sequence
        self.frames = frames  # labelled radar indices, sorted
        self.position = {r: i for i, r in enumerate(frames)}
        self.scans: dict[int, ScanParts | None] = {}  # by position; None = unreadable scan
        self.poses: dict[int, np.ndarray] = {}  # by position
        self.odometry = None
        self.odometry_next = None  # next position the sequential odometry will consume
        self.ground = None
        self.labels: dict[int, object] = {}
        self.problems: dict[int, DenserRadarError] = {}
        self.weather_filter: bool | None = None  # decided once per sequence
        self.fog_filter: bool | None = None  # the dark near-return filter (fog), decided once per sequence
        self.weather_scores: dict[int, dict] = {}  # by position: removal precision / recall vs particle truth
        self.odometry_inputs: dict[int, tuple] = {}  # by position: (lidar index, xyz, features) for the backward run
        self.quality_clouds: dict[int, np.ndarray] = {}  # by position: static points on a 0.2 m grid (thickness)
        self.lidar_times: dict[int, float] | None = None  # LiDAR index → time (s), read once ({} = unknown)


#: the weather filter's keys that only the fog filter reads (left out of the hash where it runs on no sequence)
FOG_FILTER_KEYS = ("fog_filter", "fog_max_range_m", "fog_max_reflectivity")


class GTPipeline:
    """Dense occupancy GT from stitched LiDAR.

    Args:
        config: :class:`GTConfig`.
        grid: the native radar grid; ``None`` → each sequence's own grid (``sequence.grid``).
    """

    def __init__(self, config: GTConfig | None = None, *, grid: RadarGrid | None = None):
        self.config = config if config is not None else GTConfig()
        self.native_grid_override = grid
        self.gate_spec = parse_gate(self.config.gate)
        self._state: _SequenceState | None = None

    # ------------------------------------------------------------------ configuration
    def native_grid(self, sequence) -> RadarGrid:
        return self.native_grid_override if self.native_grid_override is not None else sequence.grid

    def fine_grid(self, sequence) -> RadarGrid:
        """The GT grid: ``native.upsampled(factor)``."""
        return self.native_grid(sequence).upsampled(self.config.factor)

    def lidar_to_radar(self, sequence) -> np.ndarray:
        calib = sequence.calibration
        if self.config.z_offset_m is not None:
            calib = dataclasses.replace(calib, z_offset=self.config.z_offset_m)
        return calib.lidar_to_radar

    def config_hash(self, grid: RadarGrid, *, fog_filter_runs: bool = True) -> str:
        """Hash of the config and the native grid: what the GT files depend on. ``fog_filter_runs`` False (no
        sequence of the dataset is filtered for fog): the fog filter's keys (:data:`FOG_FILTER_KEYS`) cannot change
        the files and stay out of the hash, so GT folders of fog-free data written before the filter keep theirs."""
        gt = self.config.model_dump(mode="json")
        if not fog_filter_runs:
            gt["weather_filter"] = {k: v for k, v in gt["weather_filter"].items() if k not in FOG_FILTER_KEYS}
        return config_hash({"gt": gt, "native_grid": grid.digest()})

    def fog_filter_runs(self, sequences) -> bool:
        """Whether the fog filter runs on any of ``sequences`` (``auto``: one whose description names fog/mist)."""
        mode = self.config.weather_filter.fog_filter
        return mode == "on" or any(self._filter_on(s, mode, weather_is_fog) for s in sequences)

    def _make_odometry(self, sequence):
        spec = self.config.odometry
        reg = self.config.registration
        if spec == "loam-icp":
            return LoamIcpOdometry(max_correspondence_m=reg.max_correspondence_m, max_iterations=reg.max_iterations,
                                   covariance_neighbours=reg.covariance_neighbours, threads=reg.threads)
        if spec == "map-icp":
            return MapIcpOdometry(voxel_m=reg.source_voxel_m, map_voxel_m=reg.map_voxel_m, map_scans=reg.map_scans,
                                   max_range_m=reg.max_range_m, covariance_neighbours=reg.covariance_neighbours,
                                   initial_gate_m=reg.initial_gate_m, min_gate_m=reg.min_gate_m,
                                   degeneracy_ratio=reg.degeneracy_ratio,
                                   lever_arm_m=reg.lever_arm_m, max_iterations=reg.max_iterations,
                                   threads=reg.threads)
        if spec == "kiss-icp":
            return KissIcpOdometry(max_range_m=reg.kiss_max_range_m, voxel_m=reg.kiss_voxel_m, threads=reg.threads)
        return PoseTable.for_sequence(spec, sequence.name, sequence.root)

    def _make_ground(self) -> GroundRemover:
        g = self.config.ground.model_dump()
        return GroundRemover(g.pop("method"), **g)

    # ------------------------------------------------------------------ sequence state
    def state(self, sequence) -> _SequenceState:
        """The caches of ``sequence`` (a new sequence drops the previous one's)."""
        if self._state is None or self._state.sequence is not sequence:
            st = _SequenceState(sequence, list(sequence.labelled_radar_indices()))
            st.ground = self._make_ground()
            self._state = st
        return self._state

    def begin_sequence(self, sequence) -> None:
        """Set up ``sequence`` (caches, odometry backend): raises at once when e.g. its pose file is missing."""
        st = self.state(sequence)
        if st.odometry is None:
            st.odometry = self._make_odometry(sequence)

    def window(self, sequence, radar_index: int) -> list[int]:
        """Positions (in the labelled-frame list) of frames k−t … k+t that exist."""
        st = self.state(sequence)
        if radar_index not in st.position:
            raise DenserRadarError(f"{sequence.name}/{radar_index:05d}: not a labelled frame of the sequence")
        k = st.position[radar_index]
        t = self.config.window
        return list(range(max(0, k - t), min(len(st.frames), k + t + 1)))

    def labels(self, sequence, position: int):
        st = self.state(sequence)
        if position not in st.labels:
            st.labels[position] = sequence.read_labels(st.frames[position])
        return st.labels[position]

    # ------------------------------------------------------------------ per-scan steps
    def prepare_scan(self, sequence, radar_index: int) -> ScanParts:
        """Split, ground removal and features of the LiDAR scan of a labelled radar frame (cached)."""
        st = self.state(sequence)
        pos = st.position[radar_index]
        if pos in st.scans:
            if st.scans[pos] is None:
                raise st.problems[pos]  # the same error again (e.g. DataFormatError naming the file)
            return st.scans[pos]
        try:
            st.scans[pos] = parts = self._prepare(sequence, st, pos)
        except DenserRadarError as exc:
            st.scans[pos] = None
            st.problems[pos] = exc
            raise
        return parts

    def _prepare(self, sequence, st: _SequenceState, pos: int) -> ScanParts:
        cfg = self.config
        timings = {}
        t0 = time.perf_counter()
        labels = self.labels(sequence, pos)
        lidar_index = sequence.lidar_index_for(st.frames[pos])
        scan = sequence.read_lidar(lidar_index)
        timings["read_lidar"] = time.perf_counter() - t0
        xyz_all = scan.xyz
        weather_removed = 0
        dror, fog = self.weather_filter_on(sequence), self.fog_filter_on(sequence)
        if dror or fog:
            t0 = time.perf_counter()
            noise = self.weather_noise(scan, dror=dror, fog=fog)
            weather_removed = int(noise.sum())
            particle_rows = sim_truth.read_lidar_particles(sequence.root, lidar_index)
            if particle_rows is not None:
                is_particle = np.zeros(len(scan), dtype=bool)
                is_particle[particle_rows[particle_rows < len(scan)]] = True
                st.weather_scores[pos] = removal_scores(noise, is_particle)
            xyz_all = np.where(noise[:, None], np.float32(0), scan.xyz)  # → no-return rows, dropped by the split
            timings["weather_filter"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        s = cfg.split
        parts = split_scan(xyz_all, labels.boxes, box_scale=s.box_scale, box_margin_m=s.box_margin_m,
                           ground_clearance_m=s.ground_clearance_m, ego_box_center_m=s.ego_box_center_m,
                           ego_box_size_m=s.ego_box_size_m, min_range_m=s.min_range_m)
        timings["split"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ground = st.ground(parts.static_xyz)
        timings["ground"] = time.perf_counter() - t0
        features = None
        if cfg.odometry == "loam-icp":
            # features from every static point, ground included: its planar features pin z, roll and pitch
            t0 = time.perf_counter()
            ring = scan.field("ring")[parts.static_index] if "ring" in scan.fields else None
            f = cfg.features
            features = extract_features(parts.static_xyz, ring, neighbours=f.neighbours,
                                        planar_curvature_max=f.planar_curvature_max,
                                        edge_curvature_min=f.edge_curvature_min,
                                        max_range_jump_m=f.max_range_jump_m, planar_voxel_m=f.planar_voxel_m,
                                        edge_voxel_m=f.edge_voxel_m, num_rings=f.num_rings)
            timings["features"] = time.perf_counter() - t0
        registration_xyz = None
        if cfg.odometry == "map-icp":  # static points with the ground: it pins z, roll and pitch
            t0 = time.perf_counter()
            xyz = parts.static_xyz[np.hypot(parts.static_xyz[:, 0], parts.static_xyz[:, 1]) <=
                                   cfg.registration.max_range_m]
            registration_xyz = voxel_downsample(xyz, cfg.registration.map_voxel_m).astype(np.float32)
            timings["registration_points"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        static_ng = parts.static_xyz[~ground]
        static_ng = static_ng[voxel_thin(static_ng, cfg.stitch_voxel_m)]
        kept_xyz = np.ascontiguousarray(xyz_all[parts.kept], dtype=np.float32)
        timings["thin"] = time.perf_counter() - t0
        counts = {"points": len(scan), "static": int(parts.static_xyz.shape[0]), "ground": int(ground.sum()),
                  "static_nonground_kept": int(static_ng.shape[0]),
                  "object": int(sum(v.shape[0] for v in parts.object_points.values())),
                  "weather_removed": weather_removed}
        if features is not None:
            counts.update(planar_features=int(features.planar.shape[0]), edge_features=int(features.edges.shape[0]))
        st.quality_clouds[pos] = static_ng[voxel_thin(static_ng, 0.2)]
        ground_xyz = np.ascontiguousarray(parts.static_xyz[ground], dtype=np.float32)
        return ScanParts(lidar_index, static_ng, parts.object_points, kept_xyz, features, registration_xyz,
                         ground_xyz, counts, timings)

    @staticmethod
    def _weather_of(sequence) -> str:
        try:
            return sequence.description.get("weather", "")
        except DenserRadarError:  # no or bad description.txt: no weather known
            return ""

    def _filter_on(self, sequence, mode: str, wants) -> bool:
        """A filter's switch (``on`` / ``off``, or ``auto``: ``wants(description's weather)``) for ``sequence``."""
        return wants(self._weather_of(sequence)) if mode == "auto" else mode == "on"

    def weather_filter_on(self, sequence) -> bool:
        """Whether the weather filter runs on ``sequence`` (``auto``: its description names rain/snow/sleet/fog)."""
        st = self.state(sequence)
        if st.weather_filter is None:
            st.weather_filter = self._filter_on(sequence, self.config.weather_filter.enabled, weather_wants_filter)
        return st.weather_filter

    def fog_filter_on(self, sequence) -> bool:
        """Whether the dark near-return (fog) filter runs on ``sequence`` (``auto``: its description names fog/mist)."""
        st = self.state(sequence)
        if st.fog_filter is None:
            st.fog_filter = self._filter_on(sequence, self.config.weather_filter.fog_filter, weather_is_fog)
        return st.fog_filter

    def weather_noise(self, scan, *, dror: bool = True, fog: bool = False) -> np.ndarray:
        """``(N,)`` bool: the scan's returns the weather filter removes (no-return rows are never noise): DROR's
        outliers (``dror``) and, with ``fog`` and a ``reflectivity`` field, the fog shell's near dark returns."""
        wf = self.config.weather_filter
        xyz = scan.xyz
        has_return = np.einsum("ij,ij->i", xyz, xyz) > self.config.split.min_range_m ** 2
        noise = np.zeros(len(scan), dtype=bool)
        if fog and "reflectivity" in scan.fields:
            noise |= has_return & fog_outliers(xyz, scan.field("reflectivity"), max_range_m=wf.fog_max_range_m,
                                                max_reflectivity=wf.fog_max_reflectivity)
        if not dror:
            return noise
        ring = scan.field("ring")[has_return] if "ring" in scan.fields else None
        column_deg = azimuth_resolution_from_rings(xyz[has_return], ring, 0.35)
        res = wf.azimuth_resolution_deg or max(column_deg, elevation_resolution_from_rings(xyz[has_return], ring, 0.0))
        dror_noise = np.zeros(len(scan), dtype=bool)
        kw = {"azimuth_resolution_deg": res, "beta": wf.beta, "min_neighbours": wf.min_neighbours,
              "min_radius_m": wf.min_radius_m, "max_range_m": wf.max_range_m}
        if ring is not None:  # the range image: the same outliers as the k-d tree, several times faster
            dror_noise[has_return] = dror_outliers_organised(xyz[has_return], ring, column_step_deg=column_deg, **kw)
        else:
            dror_noise[has_return] = dror_outliers(xyz[has_return], threads=self.config.registration.threads, **kw)
        return noise | dror_noise

    def pose(self, sequence, radar_index: int) -> np.ndarray:
        """Odometry pose of the scan of a labelled frame (LiDAR → the backend's world).

        Sequential backends consume the scans in order from the first position a window asked for;
        asking for an earlier frame restarts them there (poses of one run share a world frame).
        """
        st = self.state(sequence)
        pos = st.position[radar_index]
        if pos in st.poses:
            return st.poses[pos]
        if st.odometry is None:
            st.odometry = self._make_odometry(sequence)
        if isinstance(st.odometry, PoseTable):
            parts = self.prepare_scan(sequence, radar_index)
            st.poses[pos] = st.odometry.pose(parts.lidar_index)
            return st.poses[pos]
        if st.odometry_next is not None and pos < st.odometry_next:
            st.odometry_inputs.clear()
        if st.odometry_next is None or pos < st.odometry_next:
            st.odometry.reset()
            st.poses.clear()
            st.odometry_next = pos
        while st.odometry_next <= pos:
            p = st.odometry_next
            try:
                parts = self.prepare_scan(sequence, st.frames[p])
            except DenserRadarError:
                st.odometry_next += 1  # an unreadable scan: the chain bridges it
                continue
            t0 = time.perf_counter()
            xyz = parts.registration_xyz if parts.registration_xyz is not None else parts.static_xyz
            st.poses[p] = st.odometry.next_pose(parts.lidar_index, static_xyz=xyz, features=parts.features)
            parts.timings["odometry"] = time.perf_counter() - t0
            if self.config.quality.backward_check:
                st.odometry_inputs[p] = (parts.lidar_index, xyz, parts.features)
            st.odometry_next += 1
        if pos not in st.poses:
            raise st.problems.get(pos, DenserRadarError(f"no pose for {sequence.name}/{radar_index:05d}"))
        return st.poses[pos]

    def evict(self, sequence, radar_index: int) -> None:
        """Drop cached scans no later frame's window needs (frames are processed in order)."""
        st = self.state(sequence)
        first_needed = st.position[radar_index] + 1 - self.config.window
        for pos in [p for p in st.scans if p < first_needed]:
            del st.scans[pos]
            st.labels.pop(pos, None)

    # ------------------------------------------------------------------ per-frame steps
    def stitch(self, sequence, radar_index: int) -> tuple[np.ndarray, dict]:
        """Stitched static + dynamic cloud of frame k in the *radar* frame, pre-cropped to the grid.

        Returns:
            ``(points (P, 3) float32, counts)``.
        """
        xyz, _, counts = self.stitch_tracks(sequence, radar_index)
        return xyz, counts

    def stitch_tracks(self, sequence, radar_index: int) -> tuple[np.ndarray, np.ndarray, dict]:
        """:meth:`stitch` and the ``(P,)`` int64 track id of every point (−1 = static world)."""
        st = self.state(sequence)
        k = st.position[radar_index]
        parts_k = self.prepare_scan(sequence, radar_index)
        pose_k = self.pose(sequence, radar_index)
        to_radar = self.lidar_to_radar(sequence)
        clouds, transforms, objects, used = [], [], [], []
        for pos in self.window(sequence, radar_index):
            try:
                parts = self.prepare_scan(sequence, st.frames[pos])
                pose_j = pose_k if pos == k else self.pose(sequence, st.frames[pos])
            except DenserRadarError:
                continue  # a bad neighbour scan: stitch without it
            used.append(pos)
            clouds.append(parts.static_xyz)
            transforms.append(to_radar @ invert(pose_k) @ pose_j)
            objects.append(parts.object_points)
        grid = self.fine_grid(sequence)
        static = stitch_static(clouds, transforms, keep=lambda xyz: fov_prefilter(xyz, grid))
        dynamic, track = stitch_dynamic(objects, self.labels(sequence, k).boxes, to_frame=to_radar)
        keep = fov_prefilter(dynamic, grid)
        dynamic, track = dynamic[keep], track[keep]
        counts = {"window_frames": len(used), "stitched_static": int(static.shape[0]),
                  "stitched_dynamic": int(dynamic.shape[0]),
                  "frame_points": int(parts_k.counts["points"])}
        return (np.concatenate([static, dynamic]),
                np.concatenate([np.full(static.shape[0], -1, np.int64), track]), counts)

    # ------------------------------------------------------------------ radial velocity
    def velocity_positions(self, sequence, radar_index: int) -> tuple[int | None, int, int | None]:
        """Positions of frames k−1, k, k+1 (``None`` past either end of the labelled frames)."""
        st = self.state(sequence)
        k = st.position[radar_index]
        return (k - 1 if k > 0 else None), k, (k + 1 if k + 1 < len(st.frames) else None)

    def velocity_pose_positions(self, sequence, radar_index: int) -> list[int]:
        """Positions among k±1 whose poses the velocity may use: both are in the window when t ≥ 1; with t = 0,
        k+1 (the chain gets there next anyway), and k−1 only when its pose is known or costs no chain (a pose
        table). A sequential odometry is never started earlier than the window asks: its poses, and with them
        ``occupied``, stay those of ``velocity: false``; the first frame of a t = 0 task gets a one-sided
        difference instead."""
        st = self.state(sequence)
        before, _, after = self.velocity_positions(sequence, radar_index)
        out = [after] if after is not None else []
        if before is not None and (before in st.poses or isinstance(st.odometry, PoseTable)
                                   or before in self.window(sequence, radar_index)):
            out.insert(0, before)
        return out

    def lidar_time(self, sequence, lidar_index: int) -> float:
        """Time (s) of a LiDAR scan from the sequence's time stamps; NaN when the sequence has none."""
        st = self.state(sequence)
        if st.lidar_times is None:
            try:
                st.lidar_times = dict(sequence.read_time_info())
            except DenserRadarError:
                st.lidar_times = {}
        return float(st.lidar_times.get(int(lidar_index), np.nan))

    def motion(self, sequence, radar_index: int):
        """:class:`~denserradar.gt.velocity.FrameMotion` of frame k: the radar's velocity from the odometry poses
        of k±1, each track's from its boxes (frames k±1 that cannot be read count as missing)."""
        st = self.state(sequence)
        samples = []
        k = st.position[radar_index]
        usable = set(self.velocity_pose_positions(sequence, radar_index)) | {k}
        for pos in self.velocity_positions(sequence, radar_index):
            if pos is None or pos not in usable:
                samples.append(None)
                continue
            try:
                r = st.frames[pos]
                pose = self.pose(sequence, r)  # known: process_frame computed it (in order)
                boxes = self.labels(sequence, pos).boxes
            except DenserRadarError:
                samples.append(None)
                continue
            samples.append(MotionSample(self.lidar_time(sequence, sequence.lidar_index_for(r)), pose, boxes))
        before, now, after = samples
        return frame_motion(now, before, after, lidar_to_radar=self.lidar_to_radar(sequence))

    def visibility(self, sequence, radar_index: int, occupied: np.ndarray) -> np.ndarray:
        """``(E', A')`` int16 ``visible_until`` of frame k: first returns of its own scan and ``occupied``
        (rays ending on the ground observed to their end with ``visibility_behind_ground: free``)."""
        grid = self.fine_grid(sequence)
        parts = self.prepare_scan(sequence, radar_index)
        to_radar = self.lidar_to_radar(sequence)
        own = point_cells(transform_f32(to_radar, parts.observed_xyz), grid)
        cells = np.concatenate([own, np.asarray(occupied, dtype=np.int64).reshape(-1, 3)])
        R = grid.spatial_shape[0]
        behind = self.config.visibility_behind_ground
        ground_first = None
        if behind == "free":
            ground_first = first_return(point_cells(transform_f32(to_radar, parts.ground_xyz), grid),
                                        grid.spatial_shape)
        return visible_until(first_return(cells, grid.spatial_shape), R, no_return=self.config.visibility_no_return,
                             ground_first=ground_first, behind_ground=behind)

    def gate(self, occupied: np.ndarray, radar_power: np.ndarray | None) -> np.ndarray:
        """``(M,)`` bool: occupied fine voxels passing the radar gate (all when the gate is ``none``)."""
        if self.gate_spec.kind == "none":
            return np.ones(occupied.shape[0], dtype=bool)
        if radar_power is None:
            raise ValueError(f"gate {self.config.gate!r} needs the radar tensor")
        passed = gate_cells_from_power(radar_power, self.gate_spec)
        return apply_gate(occupied, passed, factor=self.config.factor)

    def read_radar_power(self, sequence, radar_index: int) -> np.ndarray | None:
        """The frame's ``(D, R, E, A)`` power, or None when the gate needs none."""
        if self.gate_spec.kind == "none":
            return None
        frame = sequence.read_radar(radar_index)
        if frame.grid != self.native_grid(sequence):
            raise DenserRadarError(f"{sequence.name}/{radar_index:05d}: radar tensor grid {frame.grid!r} differs "
                                   f"from the GT's native grid")
        return frame.power

    def truth_quality(self, sequence, radar_index: int, occupied_ungated: np.ndarray,
                      occupied: np.ndarray) -> dict:
        """Voxel precision/recall (exact and ±1 cell) against ``sim_truth/surface_RRRRR.npy`` if present."""
        from denserradar.gt.quality import voxel_precision_recall

        surface = sim_truth.read_surface(sequence.root, radar_index)
        if surface is None:
            return {}
        grid = self.fine_grid(sequence)
        truth = unique_cells(point_cells(surface, grid), grid.spatial_shape)
        out = {}
        for name, occ in (("ungated", occupied_ungated), ("gated", occupied)):
            for tol in (0, 1):
                pr = voxel_precision_recall(occ, truth, grid.spatial_shape, tolerance_cells=tol)
                out[f"{name}_precision_tol{tol}"] = pr["precision"]
                out[f"{name}_recall_tol{tol}"] = pr["recall"]
        return out

    def process_frame(self, sequence, radar_index: int, *, radar_power: np.ndarray | None = None,
                      with_quality: bool = True) -> GTFrame:
        """The GT of one labelled radar frame (reads its radar tensor unless ``radar_power`` is given)."""
        radar_index = int(radar_index)
        timings = {}
        positions = self.window(sequence, radar_index)
        if self.config.velocity:
            positions = sorted(set(positions) | set(self.velocity_pose_positions(sequence, radar_index)))
        for pos in positions:  # per-scan steps first (timed per scan)
            try:
                self.pose(sequence, self.state(sequence).frames[pos])
            except DenserRadarError:
                if pos == self.state(sequence).position[radar_index]:
                    raise
        t0 = time.perf_counter()
        xyz, track, counts = self.stitch_tracks(sequence, radar_index)
        timings["stitch"] = time.perf_counter() - t0
        grid = self.fine_grid(sequence)
        t0 = time.perf_counter()
        idx, inside = grid.cartesian_to_cell(xyz) if xyz.shape[0] else (np.zeros((0, 3), np.int64), np.zeros(0, bool))
        xyz = xyz[inside]
        occupied_ungated = unique_cells(idx[inside], grid.spatial_shape)
        timings["voxelize"] = time.perf_counter() - t0
        velocity_ungated = source_ungated = None
        if self.config.velocity:
            # every stitched point's velocity is that of frame k's instant at its frame-k position, whichever
            # scan it came from: all of them count (frame k's own points cover only a fraction of the voxels),
            # the mean over the voxel's majority source (gt/velocity.py: voxel_velocity)
            t0 = time.perf_counter()
            per_point = point_radial_velocity(xyz, track[inside], self.motion(sequence, radar_index))
            velocity_ungated, source_ungated = voxel_velocity(idx[inside], per_point, track[inside],
                                                              occupied_ungated, grid.spatial_shape, return_source=True)
            timings["velocity"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        visible = self.visibility(sequence, radar_index, occupied_ungated)
        timings["visibility"] = time.perf_counter() - t0
        if radar_power is None and self.gate_spec.kind != "none":
            t0 = time.perf_counter()
            radar_power = self.read_radar_power(sequence, radar_index)
            timings["read_radar"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        passed = self.gate(occupied_ungated, radar_power)
        occupied = occupied_ungated[passed]
        timings["gate"] = time.perf_counter() - t0
        counts.update(stitched_points=int(xyz.shape[0]), occupied_ungated=int(occupied_ungated.shape[0]),
                      occupied=int(occupied.shape[0]))
        quality = self.truth_quality(sequence, radar_index, occupied_ungated, occupied) if with_quality else {}
        parts_k = self.prepare_scan(sequence, radar_index)
        counts["weather_removed"] = int(parts_k.counts.get("weather_removed", 0))
        scores = self.state(sequence).weather_scores.get(self.state(sequence).position[radar_index])
        if with_quality and scores:
            quality.update(weather_removed_precision=scores["precision"], weather_removed_recall=scores["recall"])
        # each scan is frame k of exactly one frame: its one-off costs are reported with that frame
        timings.update({f"scan_{name}": sec for name, sec in parts_k.timings.items()})
        return GTFrame(sequence.name, radar_index, parts_k.lidar_index, occupied,
                       occupied_ungated, visible, xyz, counts, timings, quality,
                       None if velocity_ungated is None else velocity_ungated[passed],
                       None if source_ungated is None else source_ungated[passed])

    # ------------------------------------------------------------------ odometry quality
    def odometry_quality(self, sequence) -> dict:
        """ATE / RPE of the poses computed so far against ``sim_truth/ego_poses.npz`` (if present)."""
        from denserradar.gt.quality import trajectory_errors

        st = self.state(sequence)
        truth_file = sim_truth.ego_poses_path(sequence.root)
        if not truth_file.is_file() or len(st.poses) < 2:
            return {}
        truth = PoseTable.load(truth_file)
        positions = sorted(st.poses)
        lidar = [sequence.lidar_index_for(st.frames[p]) for p in positions]
        if not all(i in truth for i in lidar):
            return {}
        return trajectory_errors(np.stack([st.poses[p] for p in positions]), np.stack([truth.pose(i) for i in lidar]))

    def quality_signals(self, sequence) -> dict:
        """Per-sequence quality signals that need no truth (:class:`~denserradar.gt.config.QualityConfig`):
        registration inlier ratio / RMS residual, forward vs backward odometry, stitched-map thickness."""
        from denserradar.geometry.kdtree import kd_tree
        from denserradar.gt.quality import chain_consistency, scan_misfit, surface_thickness

        st = self.state(sequence)
        qc = self.config.quality
        out: dict[str, float] = {}
        diags = [d for d in getattr(st.odometry, "diagnostics", {}).values() if "inlier_ratio" in d]
        if diags:
            out["inlier_ratio"] = float(np.mean([d["inlier_ratio"] for d in diags]))
            out["min_inlier_ratio"] = float(np.min([d["inlier_ratio"] for d in diags]))
            rms = [d["rms_residual_m"] for d in diags if "rms_residual_m" in d and np.isfinite(d["rms_residual_m"])]
            if rms:
                out["rms_residual_m"] = float(np.mean(rms))
            out["degenerate_scans"] = float(sum(d.get("degenerate_directions", 0) > 0 for d in diags))
        positions = sorted(p for p in st.odometry_inputs if p in st.poses)
        if qc.backward_check and len(positions) >= 3 and not isinstance(st.odometry, PoseTable):
            backward = self._make_odometry(sequence)
            rev = {}
            for p in reversed(positions):
                lidar_index, xyz, features = st.odometry_inputs[p]
                rev[p] = backward.next_pose(lidar_index, static_xyz=xyz, features=features)
            out.update(chain_consistency(np.stack([st.poses[p] for p in positions]),
                                         np.stack([rev[p] for p in positions])))
        thick = []
        have = sorted(p for p in st.quality_clouds if p in st.poses)
        sampled = have[::qc.thickness_every] if qc.thickness_every else []
        if sampled and have[-1] - sampled[-1] > qc.thickness_window:  # the end of the sequence too
            sampled.append(have[-1])
        for p in sampled:
            near = [q for q in have if abs(q - p) <= qc.thickness_window]
            if len(near) < 2:
                continue
            inv = invert(st.poses[p])
            cloud = np.concatenate([transform_f32(inv @ st.poses[q], st.quality_clouds[q]) for q in near])
            thick.append(surface_thickness(cloud))
        thick = [t for t in thick if np.isfinite(t)]
        if thick:  # the worst stretch of the sequence
            out["thickness_m"] = float(np.max(thick))
        # every scan against the surfaces of its neighbours (itself left out): the worst scan
        have_misfit = have if qc.misfit_window else []
        world = {p: transform_f32(st.poses[p], st.quality_clouds[p]) for p in have_misfit}
        trees = {p: kd_tree(world[p]) for p in have_misfit}
        misfit = {}
        for p in have_misfit:
            near = [trees[q] for q in have_misfit if 0 < abs(q - p) <= qc.misfit_window]
            if near:
                misfit[p] = scan_misfit(world[p], near, samples=qc.misfit_samples)
        misfit = {p: m for p, m in misfit.items() if np.isfinite(m)}
        if misfit:
            worst = max(misfit, key=misfit.get)
            out["scan_misfit_m"] = float(misfit[worst])
            out["scan_misfit_worst_frame"] = float(st.frames[worst])
        return out

    def sequence_report(self, sequence) -> dict:
        """Truth errors (when the simulator's poses exist) and the truth-free quality signals of a sequence."""
        return {**self.odometry_quality(sequence), **self.quality_signals(sequence)}


__all__ = ["GTFrame", "GTPipeline", "ScanParts"]
