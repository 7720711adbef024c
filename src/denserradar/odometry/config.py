"""Configuration of the radar odometry (``denserradar odometry``, the pipelines' odometry block).

Defaults were chosen on development worlds only (synthetic ``mini`` sequences, seeds 3 and 5,
``benchmarks/odometry.md``), never on the worlds the tables report.
"""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field

from denserradar.config import StrictModel, without_defaults
from denserradar.odometry.doppler import DopplerParams
from denserradar.odometry.registration import RegistrationParams


#: keys added after outputs existed (issue 25: registration recall, per-point velocity error, the planar ego-motion
#: option), left out of the output hash while they hold their defaults
HASH_NEUTRAL_KEYS = ("recall_translation_m", "recall_rotation_deg", "point_velocity_radius_m", "ego_motion")


class OdometryConfig(StrictModel):
    """Radar odometry settings (see :mod:`denserradar.odometry.doppler` and ``.registration``)."""

    points: Optional[int] = Field(None, ge=1)  # per-frame budget: the top-N points by score (None: all)
    unwrap_doppler: bool = True  # Doppler aliased on the grid's span (K-Radar: ±1.93 m/s); False: taken as is
    max_gap_s: float = Field(0.5, gt=0)  # a larger time gap between frames starts a new trajectory segment
    # a Doppler value repeated over a native cell's points (sub-cell outputs) is one measurement at the
    # cell's centre (odometry.doppler.collapse_cell_repeats); False: every point is one
    collapse_doppler_repeats: bool = True
    # with it, a Doppler column that varies inside a native cell (a cube CFAR's resampled points, a velocity head's
    # sub-cells) gives each point 1 / (points in its native cell) of a vote: one vote per cell in the aliasing
    # search, RANSAC and the inlier counts (odometry.doppler.cell_repeat_weights); False: one vote per point
    weight_cell_repeats: bool = True
    # ego-velocity
    inlier_threshold_mps: float = Field(0.25, gt=0)
    ransac_iterations: int = Field(60, ge=1)
    min_doppler_inliers: int = Field(8, ge=3)
    max_speed_mps: float = Field(30.0, gt=0)
    max_lateral_mps: float = Field(3.0, ge=0)
    # the aliasing search's score and the track's hysteresis (odometry.doppler.DopplerParams): "count" and None
    # are the estimator before 2026-12-25, which took a wrong alias on the demo's snow world (benchmarks/odometry.md)
    alias_search: Literal["cost", "count"] = "cost"
    alias_switch_margin: Optional[float] = Field(0.5, ge=0, lt=1)
    # motion gate of a tracked frame (DopplerParams.max_accel_mps2, ~0.8 g); None: none (before 2026-12-25)
    max_accel_mps2: Optional[float] = Field(8.0, gt=0)
    # "planar": ego velocity (vx, vy) with vz = 0 in the radar frame (a level-mounted radar on a ground vehicle)
    ego_motion: Literal["3d", "planar"] = "3d"
    # registration
    translation: Literal["doppler", "free"] = "doppler"
    dof: Literal["yaw", "rotation"] = "yaw"
    target: Literal["map", "scan"] = "map"
    voxel_m: float = Field(0.5, gt=0)
    max_correspondence_m: float = Field(1.0, gt=0)
    kernel_m: float = Field(0.5, gt=0)
    max_iterations: int = Field(20, ge=1)
    map_frames: int = Field(5, ge=1)
    min_points: int = Field(20, ge=3)
    min_inlier_share: float = Field(0.2, ge=0, le=1)
    gate_m: float = Field(0.5, gt=0)
    gate_deg: float = Field(3.0, gt=0)
    threads: int = Field(1, ge=1)
    # scoring
    rpe_lengths_m: Optional[list[float]] = None  # None: KITTI's 100..800 m that fit, else 1/4, 1/2, 3/4 of the path
    # registration recall (odometry.trajectory.registration_recall): a consecutive-frame registration is
    # recalled when its relative pose error is below both. The KITTI point-cloud registration convention
    # (FCGF / GeoTransformer: 2 m and 5 deg) is set for scan pairs >= 10 m apart; at 10 Hz a frame pair is
    # ~1 m of driving and every pair would pass, so the thresholds are scaled down to the frame step:
    # 0.1 m (10 % of the step, the translation RPE scale KITTI reports) and 1 deg (issue 25's proposal)
    recall_translation_m: float = Field(0.1, gt=0)
    recall_rotation_deg: float = Field(1.0, gt=0)
    # per-point velocity error (with --gt): a point matches the nearest GT voxel with a velocity within this
    # radius (m, inclusive); the evaluation's RPCD radius (eval.delta_density_m)
    point_velocity_radius_m: float = Field(0.3, gt=0)

    def hash_fields(self) -> dict:
        """The config as JSON without the keys added after outputs existed while they hold their defaults
        (:data:`HASH_NEUTRAL_KEYS`, ``config.without_defaults``): odometry folders written before keep their hash."""
        return without_defaults(self.model_dump(mode="json"), OdometryConfig().model_dump(mode="json"),
                                HASH_NEUTRAL_KEYS)

    def doppler_params(self) -> DopplerParams:
        return DopplerParams(inlier_threshold_mps=self.inlier_threshold_mps, ransac_iterations=self.ransac_iterations,
                             min_inliers=self.min_doppler_inliers, max_speed_mps=self.max_speed_mps,
                             max_lateral_mps=self.max_lateral_mps, search_score=self.alias_search,
                             switch_margin=self.alias_switch_margin, max_accel_mps2=self.max_accel_mps2,
                             cell_weights=self.weight_cell_repeats, planar=self.ego_motion == "planar")

    def registration_params(self) -> RegistrationParams:
        return RegistrationParams(translation=self.translation, dof=self.dof, target=self.target,
                                  voxel_m=self.voxel_m, max_correspondence_m=self.max_correspondence_m,
                                  kernel_m=self.kernel_m, max_iterations=self.max_iterations,
                                  map_frames=self.map_frames, min_points=self.min_points,
                                  min_inlier_share=self.min_inlier_share, gate_m=self.gate_m,
                                  gate_deg=self.gate_deg, threads=self.threads)


__all__ = ["OdometryConfig"]
