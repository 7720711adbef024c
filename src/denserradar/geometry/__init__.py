"""Radar geometry: axes, index ↔ physical ↔ Cartesian, the 2× occupancy grid, SE(3), calibration."""

from denserradar.geometry.grid import RadarGrid, cartesian_to_polar, polar_to_cartesian
from denserradar.geometry.se3 import Calibration, box_pose, invert, make_pose, rot_z, transform_points

__all__ = ["RadarGrid", "Calibration", "cartesian_to_polar", "polar_to_cartesian", "box_pose", "invert",
           "make_pose", "rot_z", "transform_points"]
