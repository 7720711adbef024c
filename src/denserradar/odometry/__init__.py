"""Radar odometry from any detector's point clouds: Doppler ego-velocity, registration, trajectory scores.

* :mod:`.doppler` — ego-velocity from the Doppler of static points (RANSAC + Cauchy IRLS, aliasing unwrapped).
* :mod:`.registration` — :class:`~.registration.RadarOdometry`, frame by frame.
* :mod:`.trajectory` — TUM files, ATE, KITTI-style RPE, velocity error.
* :mod:`.runner` — ``denserradar odometry`` over a dataset and several methods.

Layer: beside ``gt/``, ``cfar/``, ``metrics/``; imports only ``io/``, ``geometry/`` (and ``report/`` figures).
"""
