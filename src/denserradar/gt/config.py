"""Dense ground-truth configuration (owned by the gt package).

Every field that changes the ground truth lives here, so the config hash stored in ``GT_DIR/meta.json``
changes with it (a rerun with another config never mixes with old output). Options that do not change
the result (workers, progress, saving the stitched cloud) are command-line flags, not config.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from denserradar.config import StrictModel


class SplitConfig(StrictModel):
    """Static/dynamic split by the labelled boxes, and the ego vehicle's own returns."""

    box_scale: float = Field(1.1, gt=0)  # each box dimension multiplied by this before point-in-box
    box_margin_m: float = Field(0.1, ge=0)  # plus this margin on every side (m)
    ground_clearance_m: float = Field(0.15, ge=0)  # object points below box bottom + this are ground (m)
    ego_box_center_m: tuple[float, float, float] = (0.3, 0.0, -1.0)  # ego vehicle box, LiDAR frame (m)
    ego_box_size_m: tuple[float, float, float] = (5.2, 2.4, 2.6)  # full l, w, h (m); 0 → no ego removal
    min_range_m: float = Field(0.5, ge=0)  # returns closer than this to the LiDAR are dropped (m)


class GroundConfig(StrictModel):
    """Ground removal on the static part of each scan."""

    method: Literal["ransac", "patchwork", "none"] = "ransac"
    distance_m: float = Field(0.15, gt=0)  # inlier distance to the plane (m); wall bottoms within it count as ground
    iterations: int = Field(100, ge=1)  # RANSAC hypotheses (candidates are mostly ground: few suffice)
    max_tilt_deg: float = Field(12.0, gt=0, le=90)  # plane normals further than this from +z are rejected
    height_band_m: float = Field(0.8, gt=0)  # RANSAC candidates: z below the low reference height + this
    reference_percentile: float = Field(2.0, ge=0, le=50)  # low reference height = this z percentile
    reference_range_m: float = Field(40.0, gt=0)  # ... of the points within this horizontal range (m)
    sample_points: int = Field(4000, ge=100)  # candidates scored per hypothesis (random subset)
    seed: int = 0
    patchwork_sensor_height_m: float = Field(1.8, gt=0)  # patchwork++: LiDAR height above the ground (m)
    patchwork_max_range_m: float = Field(120.0, gt=0)  # patchwork++ labels points beyond as non-ground


class FeatureConfig(StrictModel):
    """LOAM curvature features on the scan rings (used by the ``loam-icp`` odometry)."""

    neighbours: int = Field(5, ge=1)  # points on each side along the ring for the curvature
    planar_curvature_max: float = Field(0.01, gt=0)  # c below → planar feature
    edge_curvature_min: float = Field(0.1, gt=0)  # c above → corner (edge) feature
    max_range_jump_m: float = Field(1.0, gt=0)  # neighbour range jumps above this mark occlusion edges
    planar_voxel_m: float = Field(0.4, ge=0)  # planar features thinned on this voxel grid (0 = all)
    edge_voxel_m: float = Field(0.2, ge=0)  # corner features thinned on this voxel grid (0 = all)
    num_rings: int = Field(64, ge=1)  # only used when a scan has no ``ring`` field (rings from elevation)


class RegistrationConfig(StrictModel):
    """The ICP core of the LiDAR odometry."""

    max_correspondence_m: float = Field(1.0, gt=0)
    max_iterations: int = Field(30, ge=1)
    covariance_neighbours: int = Field(10, ge=5)  # GICP covariances from this many feature neighbours
    threads: int = Field(1, ge=1)  # small_gicp threads (its default is 1)
    # map-icp (gt/registration.py): scan-to-local-map GICP, constant-velocity prior, adaptive gate,
    # Geman-McClure kernel, degeneracy-aware updates; values chosen on the development worlds of benchmarks/gt.md
    map_voxel_m: float = Field(0.3, gt=0)  # registered scans enter the local map on this grid (m)
    source_voxel_m: float = Field(0.6, gt=0)  # each scan is registered with points averaged on this grid (m)
    map_scans: int = Field(10, ge=1)  # scans in the local map
    max_range_m: float = Field(80.0, gt=0)  # registration uses points within this horizontal range (m)
    initial_gate_m: float = Field(2.0, gt=0)  # correspondence gate before any motion was seen (m)
    min_gate_m: float = Field(0.3, gt=0)  # lower bound of the adaptive (3σ) gate (m); 0.3 vs 0.5 on dev seed 101
    degeneracy_ratio: float = Field(1e-2, ge=0, lt=1)  # Hessian eigenvalue / largest below → prior direction
    lever_arm_m: float = Field(10.0, gt=0)  # metres per radian when comparing eigenvalues
    kiss_max_range_m: float = Field(100.0, gt=0)  # kiss-icp backend
    kiss_voxel_m: float | None = None  # kiss-icp voxel size (None → its max_range / 100)


class WeatherFilterConfig(StrictModel):
    """LiDAR weather-noise removal before stitching (gt/weather.py: DROR, Charron et al. 2018)."""

    enabled: Literal["auto", "on", "off"] = "auto"  # auto: on when description.txt's weather is rain/snow/sleet/fog
    beta: float = Field(3.0, gt=0)  # search radius multiplier (Charron et al.: 3)
    min_neighbours: int = Field(3, ge=1)  # fewer neighbours within the radius → noise (Charron et al.: 3)
    min_radius_m: float = Field(0.04, ge=0)  # smallest search radius (m) (Charron et al.: 0.04)
    max_range_m: float = Field(30.0, gt=0)  # points beyond are kept untested (particles are short-range) (m)
    azimuth_resolution_deg: float | None = None  # None → max(column step, ring spacing) measured on the scan
    # fog: DROR keeps a fog bank's dense shell of returns; near, dark returns are removed too (gt/weather.py,
    # fog_outliers; LIOR's low-intensity stage). auto: when description.txt's weather is fog/mist; needs the scan's
    # reflectivity field (skipped without it). Thresholds chosen on the all-weather training world (seed 7):
    # 100 % of its fog returns, none of its surfaces (benchmarks/allweather.md)
    fog_filter: Literal["auto", "on", "off"] = "auto"
    fog_max_range_m: float = Field(5.0, gt=0)  # 3D range (m); the fog returns peak at 1.8-2.4 m (overlap range)
    fog_max_reflectivity: float = Field(10.0, ge=0)  # Ouster reflectivity (1-100 = albedo %): darker than dry asphalt


class QualityConfig(StrictModel):
    """Per-sequence quality signals that need no truth (gt/quality.py) and the limits that flag a sequence.

    Signals: ``inlier_ratio`` / ``rms_residual_m`` (registration, mean over the scans; map-icp and loam-icp),
    ``fb_rpe_m`` / ``fb_end_m`` (forward vs backward odometry over the same scans), ``thickness_m`` (mean
    point-to-plane thickness of the stitched static map around sampled frames, the worst of them),
    ``scan_misfit_m`` (each scan's median point-to-plane distance to the surfaces of the ``misfit_window``
    scans on either side, itself left out; the worst scan, whose radar index is ``scan_misfit_worst_frame``).

    Limits chosen on the development worlds only (seeds 101, 102, clear, and 102 in heavy snow; 2 × 40 frames;
    the distributions are in benchmarks/gt.md): clean sequences with loam-icp or map-icp have a worst-scan misfit
    of 11–14 mm (21–24 mm where loam-icp drifted by 0.27–0.37 m), sequences with one pose moved by 0.1 m / 0.4°
    69–109 mm and by 0.3 m / 1.1° 115–207 mm, so ``max_scan_misfit_m = 0.05`` passes the clean ones and flags
    every corrupted one. The stitched thickness does not separate them (clean 15–49 mm, one pose moved by 0.3 m
    20–50 mm: the other scans of the window dilute it), so it only bounds a generally smeared map.
    """

    backward_check: bool = True  # run the odometry backwards too (doubles the odometry's cost)
    thickness_every: int = Field(10, ge=0)  # thickness of the stitched map around every this-many-th frame and
    # the last one (0: off)
    thickness_window: int = Field(5, ge=1)  # ... stitching this many scans on each side
    misfit_window: int = Field(2, ge=0)  # each scan against the scans this many positions before and after (0: off)
    misfit_samples: int = Field(1000, ge=10)  # points of each scan whose misfit is measured
    min_inlier_ratio: float | None = 0.7
    max_rms_residual_m: float | None = 0.08
    max_fb_rpe_m: float | None = 0.02
    max_fb_end_m: float | None = 0.5
    max_thickness_m: float | None = 0.06
    max_scan_misfit_m: float | None = 0.05

    def limits(self) -> dict:
        return {k: v for k, v in self.model_dump().items() if k.startswith(("min_", "max_"))}


class GTConfig(StrictModel):
    window: int = Field(10, ge=0)  # t: frames stitched before and after frame k (0 = single frame)
    # loam-icp (the paper's; meets the targets on every reported world, benchmarks/gt.md) | map-icp (scan-to-map,
    # degeneracy-aware; more accurate on every world measured since its SE(3) fix, but 4.5-5x loam-icp's odometry
    # CPU, which takes the GT under 5 frames/s: not the default, benchmarks/gt.md) | kiss-icp | truth | file:PATH
    odometry: str = "loam-icp"
    gate: str = "top30"  # radar-intensity gate: top30 | topP | percentile:P | abs:LOG10 | none
    factor: int = Field(2, ge=1, le=4)  # GT grid = grid.upsampled(factor); 1 = the native grid
    z_offset_m: float | None = None  # radar↔LiDAR vertical offset; None → the sequence's calibration
    stitch_voxel_m: float = Field(0.05, ge=0)  # each scan's kept points thinned on this grid (0 = off)
    visibility_no_return: Literal["unobserved", "free"] = "unobserved"  # rays without any LiDAR return
    # rays whose first return is the ground: "free" = observed to their end (behind the ground is earth, so
    # the radar's ground-bounce ghosts there are negatives); "unobserved" = as behind any other return
    visibility_behind_ground: Literal["unobserved", "free"] = "free"
    # radial velocity of every occupied voxel (gt/velocity.py: odometry for the static world, box tracks for
    # objects), stored as radial_velocity_mps; cost measured in benchmarks/gt.md ("Radial velocity")
    velocity: bool = True
    split: SplitConfig = Field(default_factory=SplitConfig)
    ground: GroundConfig = Field(default_factory=GroundConfig)
    features: FeatureConfig = Field(default_factory=FeatureConfig)
    registration: RegistrationConfig = Field(default_factory=RegistrationConfig)
    weather_filter: WeatherFilterConfig = Field(default_factory=WeatherFilterConfig)
    quality: QualityConfig = Field(default_factory=QualityConfig)

    @field_validator("odometry")
    @classmethod
    def _check_odometry(cls, value: str) -> str:
        if value in ("map-icp", "loam-icp", "kiss-icp", "truth") or (value.startswith("file:") and len(value) > 5):
            return value
        raise ValueError(f"odometry must be map-icp, loam-icp, kiss-icp, truth or file:PATH, got {value!r}")

    @field_validator("gate")
    @classmethod
    def _check_gate(cls, value: str) -> str:
        from denserradar.gt.gate import parse_gate

        parse_gate(value)  # raises ValueError with the accepted forms
        return value
